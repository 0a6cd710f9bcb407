"""benchmarks/kernel_compile.py's command line: variants and batch checked before any process starts."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))

import kernel_compile  # noqa: E402


def test_variants_parse_and_bad_ones_name_the_flag(tmp_path):
    assert kernel_compile.parse_variant("4:1") == (4, 1)
    for bad in ("4", "0:1", "4:2", "a:b"):
        with pytest.raises(Exception, match="--variants: .* is not ITERATIONS:FRAMES"):
            kernel_compile.parse_variant(bad)
    out = tmp_path / "never.json"
    with pytest.raises(SystemExit, match="--batch must be >= 1"):
        kernel_compile.main(["--batch", "0", "--out", str(out)])
    assert not out.exists()
