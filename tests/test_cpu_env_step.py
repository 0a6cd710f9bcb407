"""benchmarks/cpu_env_step.py: its table and JSON at a tiny size, and its refusals."""

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
import cpu_env_step  # noqa: E402


def test_times_each_state_count(tmp_path, capsys):
    out = tmp_path / "step.json"
    cpu_env_step.main(["--states", "1", "2", "--calls", "3", "--dynamics", "kinematic", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["states"] for r in rows] == [1, 2]
    assert all(r["ms_per_call"] > 0 and r["ms_per_state"] == pytest.approx(r["ms_per_call"] / r["states"]) for r in rows)
    assert "| 2 |" in capsys.readouterr().out


@pytest.mark.parametrize("flags", [["--states", "0"], ["--calls", "0"], ["--dynamics", "fast"]])
def test_bad_flags_are_refused_by_name(flags, capsys):
    with pytest.raises(SystemExit) as e:
        cpu_env_step.main(flags + ["--out", "/dev/null"])
    assert e.value.code == 2
    assert flags[0] in capsys.readouterr().err
