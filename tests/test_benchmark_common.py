"""benchmarks/common.py: the machine a figure names, where its results go, how a call is timed."""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import common


def test_cpu_model_reads_the_first_model_name(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD  EPYC 7B13\n\n"
        "processor\t: 1\nmodel name\t: something else\n"
    )
    assert common.cpu_model(str(info)) == "AMD EPYC 7B13"


def test_cpu_model_adds_the_family_and_model_numbers(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\n\n"
        "processor\t: 1\ncpu family\t: 6\nmodel\t\t: 85\nmodel name\t: AMD EPYC\n"
    )
    assert common.cpu_model(str(info)) == "AMD EPYC (family 25 model 1)"


def test_cpu_model_is_empty_without_the_file_or_the_field(tmp_path):
    assert common.cpu_model(str(tmp_path / "missing")) == ""
    (tmp_path / "arm").write_text("processor\t: 0\nBogoMIPS\t: 50.00\n")
    assert common.cpu_model(str(tmp_path / "arm")) == ""


def test_cpu_machine_names_the_model_and_the_cores(monkeypatch):
    monkeypatch.setattr(common, "cpu_model", lambda: "Intel(R) Xeon(R) CPU @ 2.00GHz")
    monkeypatch.setattr(common.os, "cpu_count", lambda: 2)
    assert common.cpu_machine().startswith("Intel(R) Xeon(R) CPU @ 2.00GHz, ")
    assert common.cpu_machine().endswith(", 2 cores")
    monkeypatch.setattr(common, "cpu_model", lambda: "")
    assert not common.cpu_machine().startswith(", ")


def test_a_card_is_the_gpu_model_or_the_cpu_model():
    assert common.card_of("NVIDIA H100 80GB HBM3", "gpu") == "h100"
    assert common.card_of("NVIDIA H200", "gpu") == "h200"
    assert common.card_of("", "cpu", "AMD EPYC (family 23 model 49)") == "cpu-amd-epyc-family-23-model-49"
    assert common.card_of("", "cpu", "Intel(R) Xeon(R) CPU @ 2.00GHz") == "cpu-intel-r-xeon-r-cpu-2-00ghz"


def test_results_go_to_the_benchmarks_card_file_with_the_command(tmp_path, monkeypatch):
    monkeypatch.setattr(common, "card", lambda: "h100")
    monkeypatch.setattr(common.sys, "argv", ["benchmarks/memory.py", "--agents", "8"])
    out = common.Results("memory", tmp_path)
    out.save({"rows": [1]})
    out.write_md("| a |\n|---|")
    assert (tmp_path / "memory" / "h100.json").is_file()
    text = (tmp_path / "memory" / "h100.md").read_text()
    assert text.startswith("`python benchmarks/memory.py --agents 8` on ") and text.rstrip().endswith("| a |\n|---|")
    out.save({"rows": [2]})  # a rerun overwrites
    assert common.json.loads((tmp_path / "memory" / "h100.json").read_text())["rows"] == [2]


def test_timing_takes_at_least_the_repeats_and_the_min_time():
    """common.time_calls (env_throughput's and step_profile's): a warm-up, then at least ``repeats`` calls
    and ``min_time`` seconds of them, the median returned and every call's seconds recorded."""
    import time

    import jax.numpy as jnp

    calls = []

    def slow(x):
        calls.append(1)
        time.sleep(0.002)
        return x + 1

    runs = []
    compile_s, median_s, out = common.time_calls(slow, jnp.zeros(()), repeats=3, min_time=0.05, runs=runs)
    # The calls fill min_time of wall-clock, the loop's own moments between them included: their sum falls
    # short of it by those moments (a few microseconds a call), never by a whole call.
    assert len(runs) >= 3 and sum(runs) + max(runs) >= 0.05 and float(out) == 1.0
    assert len(calls) > len(runs) + 1  # the first call and the 0.1 s warm-up are not timed
    assert min(runs) <= median_s <= max(runs) and median_s >= 0.002
    few = []
    common.time_calls(slow, jnp.zeros(()), repeats=4, runs=few)  # no min_time: exactly the repeats
    assert len(few) == 4
