"""benchmarks/xla_flags_ab.py: each leg runs the script in a fresh process under its own XLA flags."""

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import xla_flags_ab  # noqa: E402

# A stand-in benchmark: its "rate" is the number of flags it was given, and it reports the cache setting it saw.
SCRIPT = """import json, os, sys
out = sys.argv[sys.argv.index("--out") + 1]
flags = os.environ.get("XLA_FLAGS", "").split()
json.dump({"rows": [{"rate": len(flags) or 0.5, "cache": os.environ.get("JAX_ENABLE_COMPILATION_CACHE"),
                     "loops": float(os.environ.get("NETM_TEST_VAR", "0"))}], "tag": sys.argv[1]}, open(out, "w"))
"""


def test_legs_get_their_flags_and_a_ratio_to_the_first(tmp_path, capsys, monkeypatch):
    script, out = tmp_path / "bench.py", tmp_path / "ab.json"
    script.write_text(SCRIPT)
    monkeypatch.setenv("XLA_FLAGS", "--base_flag=1")
    xla_flags_ab.main(["--metric", "rows.0.rate", "--leg", "default=", "--leg", "two=--a=1 --b=2", "--out", str(out), "--", str(script), "x"])
    rows = json.loads(out.read_text())["rows"]
    assert [(r["leg"], r["value"]) for r in rows] == [("default", 1.0), ("two", 3.0)]  # the base flag kept, the leg's added
    table = capsys.readouterr().out
    assert "| two | --a=1 --b=2 | 3 | 3.00x |" in table


def test_several_metrics_get_a_column_each(tmp_path, capsys, monkeypatch):
    script, out = tmp_path / "bench.py", tmp_path / "ab.json"
    script.write_text(SCRIPT)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    xla_flags_ab.main(["--metric", "rows.0.rate", "--metric", "rows.0.rate", "--lower-is-better", "--leg", "one=--a=1",
                       "--leg", "two=--a=1 --b=2", "--out", str(out), "--", str(script), "x"])  # fmt: skip
    rows = json.loads(out.read_text())["rows"]
    assert rows[1]["values"] == {"rows.0.rate": 2.0} and rows[1]["value"] == 2.0
    assert "| two | --a=1 --b=2 | 2 | 0.50x | 2 | 0.50x |" in capsys.readouterr().out  # lower is better: 1 / 2


def test_bad_invocations_name_what_is_wrong(tmp_path, capsys):
    script = tmp_path / "bench.py"
    script.write_text(SCRIPT)
    for argv, message in (
        (["--metric", "rows.0.rate", "--leg", "nameless", "--", str(script)], "expected NAME=FLAGS"),
        (["--metric", "rows.0.rate", "--leg", "a=", "--", str(tmp_path / "missing.py")], "is not a file"),
        (["--metric", "rows.0.rate", "--leg", "a=", "--leg", "a=--x=1", "--", str(script)], "names must differ"),
        (["--metric", "rows.0.rate", "--leg", "a=", "--", str(script), "--out", "f"], "set by each leg"),
        (["--metric", "rows.0.nope", "--leg", "a=", "--out", str(tmp_path / "o.json"), "--", str(script)], "no 'nope'"),
        (["--metric", "rows.0.cache", "--leg", "a=", "--out", str(tmp_path / "o.json"), "--", str(script)], "not a number"),
    ):
        with pytest.raises(SystemExit):
            xla_flags_ab.main(argv)
        assert message in capsys.readouterr().err, argv
    with pytest.raises(SystemExit, match="usage"):
        xla_flags_ab.main(["--metric", "x", "--leg", "a="])


def test_a_legs_var_words_set_the_environment_not_xla_flags(tmp_path, monkeypatch):
    script, out = tmp_path / "bench.py", tmp_path / "ab.json"
    script.write_text(SCRIPT)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    xla_flags_ab.main(["--metric", "rows.0.loops", "--metric", "rows.0.rate", "--leg", "plain=", "--leg", "var=NETM_TEST_VAR=7 --a=1",
                       "--out", str(out), "--", str(script), "x"])  # fmt: skip
    rows = json.loads(out.read_text())["rows"]
    assert rows[1]["values"] == {"rows.0.loops": 7.0, "rows.0.rate": 1.0}  # the variable set, one XLA flag only
    with pytest.raises(SystemExit):
        xla_flags_ab.main(["--metric", "rows.0.rate", "--leg", "bad=lowercase", "--", str(script)])
