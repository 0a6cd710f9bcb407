"""benchmarks/cpu_matmul_ceiling.py: each leg in a fresh process with its cores and devices; the FLOP count of its chain."""

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import cpu_matmul_ceiling  # noqa: E402


def test_legs_run_with_their_cores_and_devices(tmp_path, capsys):
    out = tmp_path / "ceiling.json"
    assert cpu_matmul_ceiling.main(["--agents", "2", "--reps", "1", "--out", str(out)]) == 0
    legs = json.loads(out.read_text())["legs"]
    assert [leg["devices"] for leg in legs] == [d for _, d in cpu_matmul_ceiling.LEGS]
    assert legs[2]["cores"] == 1 and legs[2]["leg"] == "1 core, 1 device"
    assert legs[1]["leg"] == cpu_matmul_ceiling.leg_name(legs[1]["cores"], 2)
    for leg in legs:  # the rate is the chain's FLOPs over its time: 2 * agents * 64 * 256 * 256 * 20
        flop = 2 * 2 * 64 * 256 * 256 * 20
        assert leg["gflops_at_min"] == pytest.approx(flop / (leg["ms_min"] / 1e3) / 1e9)
    assert f"| 2 | batched | {legs[1]['leg']} |" in capsys.readouterr().out


def test_an_odd_agent_count_skips_the_two_device_leg(tmp_path):
    out = tmp_path / "ceiling.json"
    assert cpu_matmul_ceiling.main(["--agents", "1", "--reps", "1", "--out", str(out)]) == 0
    assert [(leg["devices"], leg["cores"] == 1) for leg in json.loads(out.read_text())["legs"]] == [(1, False), (1, True)]


def test_rows_set_each_legs_batch(tmp_path):
    out = tmp_path / "ceiling.json"
    assert cpu_matmul_ceiling.main(["--agents", "1", "--rows", "8", "--reps", "1", "--out", str(out)]) == 0
    legs = json.loads(out.read_text())["legs"]
    assert [leg["rows"] for leg in legs] == [8, 8]
    for leg in legs:  # 2 * agents * rows * 256 * 256 * 20
        assert leg["gflops_at_min"] == pytest.approx(2 * 1 * 8 * 256 * 256 * 20 / (leg["ms_min"] / 1e3) / 1e9)


def test_separate_dots_run_on_one_device_only(tmp_path):
    out = tmp_path / "ceiling.json"
    argv = ["--agents", "2", "--rows", "8", "--forms", "batched", "separate", "--reps", "1", "--out", str(out)]
    assert cpu_matmul_ceiling.main(argv) == 0
    legs = json.loads(out.read_text())["legs"]
    assert [(leg["form"], leg["devices"]) for leg in legs] == [("batched", 1), ("batched", 2), ("batched", 1), ("separate", 1), ("separate", 1)]
    for leg in legs:  # the same FLOPs in either form: 2 * agents * rows * 256 * 256 * 20
        assert leg["gflops_at_min"] == pytest.approx(2 * 2 * 8 * 256 * 256 * 20 / (leg["ms_min"] / 1e3) / 1e9)


def test_bad_counts_are_refused_by_name():
    with pytest.raises(SystemExit):
        cpu_matmul_ceiling.main(["--reps", "0"])
