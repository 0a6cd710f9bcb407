"""netm_jax/xla_flags.py: the flags set before jax starts, and the command line's one CPU device per core."""

import os
import subprocess
import sys

import pytest

from netm_jax import xla_flags


@pytest.fixture
def flags(monkeypatch):
    """Run apply_cpu_flags against a given XLA_FLAGS and core count; returns the flags it leaves."""

    def run(before, cores, **kw):
        if before is None:
            monkeypatch.delenv("XLA_FLAGS", raising=False)
        else:
            monkeypatch.setenv("XLA_FLAGS", before)
        monkeypatch.setattr(xla_flags, "cpu_cores", lambda: cores)
        xla_flags.apply_cpu_flags(**kw)
        return os.environ.get("XLA_FLAGS")

    return run


def test_one_host_device_per_core_only_when_asked(flags):
    fusion = xla_flags.CPU_FLAG if xla_flags._jaxlib_accepts_flag() else ""
    assert flags(None, 4, host_devices=True) == f"{fusion} --xla_force_host_platform_device_count=4".strip()
    assert "device_count" not in (flags(None, 4) or "")  # tests and the library keep XLA's one CPU device
    assert "device_count" not in (flags(None, 1, host_devices=True) or "")  # one core: nothing to split over


def test_a_count_the_user_set_is_kept(flags):
    out = flags("--xla_force_host_platform_device_count=1", 8, host_devices=True)
    assert out.count("device_count") == 1 and "device_count=1" in out


def test_flags_already_there_are_left_alone(flags):
    before = f"{xla_flags.CPU_FLAG} --xla_force_host_platform_device_count=3"
    assert flags(before, 2, host_devices=True) == before


def test_jax_then_has_one_cpu_device_per_core():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = (
        "from netm_jax.xla_flags import apply_cpu_flags, cpu_cores; apply_cpu_flags(host_devices=True); "
        "import jax; print(len(jax.devices('cpu')), cpu_cores())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env={**env, "JAX_PLATFORMS": "cpu"}, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    devices, cores = map(int, out.stdout.split())
    assert devices == cores


def test_fast_compile_adds_its_flags_once_and_keeps_the_users(flags):
    out = flags(None, 2, fast_compile=True)
    for f in xla_flags.FAST_COMPILE_FLAGS:
        assert out.split().count(f) == 1
    assert flags(out, 2, fast_compile=True) == out  # applied twice: the same flags
    mine = flags("--xla_backend_optimization_level=2", 2, fast_compile=True)
    assert "--xla_backend_optimization_level=2" in mine and "--xla_backend_optimization_level=1" not in mine
    assert "optimization_level" not in (flags(None, 2) or "")  # the library and the command line keep XLA's default


def test_learner_options_turn_the_fusion_emitters_on_for_the_cpu_alone(monkeypatch):
    monkeypatch.setattr(xla_flags, "_jaxlib_accepts_flag", lambda: True)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_backend_optimization_level=2")
    assert xla_flags.learner_compiler_options("cpu") == {"xla_cpu_use_fusion_emitters": True}
    assert xla_flags.learner_compiler_options("gpu") == {}
    monkeypatch.setattr(xla_flags, "_jaxlib_accepts_flag", lambda: False)  # jaxlib 0.11 has no such option
    assert xla_flags.learner_compiler_options("cpu") == {}


def test_learner_options_leave_the_emitters_off_at_optimisation_level_zero(monkeypatch):
    # At level 0 the emitters' learner goes NaN on a Zen 3 EPYC; at the tests' level 1 the emitters stay on.
    monkeypatch.setattr(xla_flags, "_jaxlib_accepts_flag", lambda: True)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true")
    assert xla_flags.learner_compiler_options("cpu") == {}
    monkeypatch.setenv("XLA_FLAGS", " ".join(xla_flags.FAST_COMPILE_FLAGS))
    assert xla_flags.learner_compiler_options("cpu") == {"xla_cpu_use_fusion_emitters": True}
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=2 --xla_backend_optimization_level=0")
    assert xla_flags.learner_compiler_options("cpu") == {}
