"""benchmarks/timing.py: the machine a CPU figure names."""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import timing  # noqa: E402


def test_cpu_model_reads_the_first_model_name(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD  EPYC 7B13\n\n"
                    "processor\t: 1\nmodel name\t: something else\n")
    assert timing.cpu_model(str(info)) == "AMD EPYC 7B13"


def test_cpu_model_adds_the_family_and_model_numbers(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\n\n"
                    "processor\t: 1\ncpu family\t: 6\nmodel\t\t: 85\nmodel name\t: AMD EPYC\n")
    assert timing.cpu_model(str(info)) == "AMD EPYC (family 25 model 1)"


def test_cpu_model_is_empty_without_the_file_or_the_field(tmp_path):
    assert timing.cpu_model(str(tmp_path / "missing")) == ""
    (tmp_path / "arm").write_text("processor\t: 0\nBogoMIPS\t: 50.00\n")
    assert timing.cpu_model(str(tmp_path / "arm")) == ""


def test_cpu_machine_names_the_model_and_the_cores(monkeypatch):
    monkeypatch.setattr(timing, "cpu_model", lambda: "Intel(R) Xeon(R) CPU @ 2.00GHz")
    monkeypatch.setattr(timing.os, "cpu_count", lambda: 2)
    assert timing.cpu_machine().startswith("Intel(R) Xeon(R) CPU @ 2.00GHz, ")
    assert timing.cpu_machine().endswith(", 2 cores")
    monkeypatch.setattr(timing, "cpu_model", lambda: "")
    assert not timing.cpu_machine().startswith(", ")
