"""Seeds split over several devices (netm_jax/sharding.py) give the single-device results.

The XLA flag that fakes 4 CPU devices must be set before jax starts, so the runs happen in a fresh
process (tests/sharded_runs.py). Equal up to float rounding, not bitwise: XLA compiles a different
program for each per-device batch (a batch of one seed is squeezed away), which rounds differently.
Measured after 4 tiny episodes: CPU backend, the agents' parameters within 4e-6 relative, also for
a run stopped on 4 devices and resumed on 2 (the logged metrics were bitwise equal in one run here,
not in a clean-clone CI run). The CPU backend's IK Jacobians are computed in float32 by a program
compiled per batch of states, so they round differently per device count, and after 4 episodes one
near-zero parameter of the resumed run is 2.2e-6 off (2e-4 relative), hence atol 1e-5 for the
parameters as for the metrics; MJX backend, metrics within 1e-5 relative (MJX's kinematics rounds
differently too). The same holds for vmap over 2 seeds against separate runs (test_train).
"""

import json
import os
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest
from flax import serialization

from netm_jax.sharding import divisors, resolve_devices
from netm_jax.validation import ConfigError

SCRIPT = pathlib.Path(__file__).with_name("sharded_runs.py")


def _runs(tmp_path, backend):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path), backend], env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


SLOW = pytest.mark.skipif(not os.environ.get("NETM_SLOW_TESTS"), reason="minutes on CPU; NETM_SLOW_TESTS=1 runs it")


# cpu-jit: the jitted loop, MuJoCo C's callback on every device (its resume: test_checkpoint.py; 80 s on CI's CPU).
@pytest.mark.parametrize("backend", ["cpu", pytest.param("cpu-jit", marks=SLOW)])
def test_cpu_backend_equal_to_rounding_across_device_counts_and_resume(tmp_path, backend):
    runs = _runs(tmp_path, backend)
    base = runs["devices=1"]
    assert sorted(runs) == ["4 then resumed on 2", "devices=1"]
    assert base["devices"] == 1 and runs["4 then resumed on 2"]["devices"] == 2

    def agent(path):
        return jax.tree.leaves(serialization.msgpack_restore(pathlib.Path(path).read_bytes()))

    for name, run in runs.items():
        for k, v in base["metrics"].items():
            np.testing.assert_allclose(
                np.asarray(run["metrics"][k], float), np.asarray(v, float), rtol=1e-4, atol=1e-5, err_msg=f"{name}: {k}"
            )
        # The jitted loop's whole program rounds differently per device count: one parameter of 4,224 was
        # 1.3e-5 off after the resume on 2, so 5e-5 there.
        atol = 5e-5 if backend == "cpu-jit" else 1e-5
        for a, b in zip(agent(base["agent"]), agent(run["agent"])):
            np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-4, atol=atol, err_msg=name)
    assert len(set(map(tuple, np.asarray(base["metrics"]["reward"])[:, :1].tolist()))) == 4  # four distinct seeds


@pytest.mark.skipif(
    not os.environ.get("NETM_SLOW_TESTS"), reason="two MJX compiles (minutes on CPU); NETM_SLOW_TESTS=1 runs it"
)
def test_mjx_backend_equal_to_rounding_across_device_counts(tmp_path):
    runs = _runs(tmp_path, "mjx")
    base, four = runs["devices=1"], runs["devices=4"]
    assert four["devices"] == 4
    for k, v in base["metrics"].items():
        np.testing.assert_allclose(
            np.asarray(four["metrics"][k], float), np.asarray(v, float), rtol=1e-4, atol=1e-5, err_msg=k
        )


def test_device_count_resolution_and_errors():
    assert divisors(6) == [1, 2, 3, 6]
    assert resolve_devices(6, None, available=4) == 3  # all that divide the seeds evenly
    assert resolve_devices(3, 0, available=4) == 3
    assert resolve_devices(5, 0, available=4) == 1
    assert resolve_devices(4, 2, available=4) == 2
    with pytest.raises(ConfigError, match=r"devices=4 does not divide seeds=6.*\[1, 2, 3\]"):
        resolve_devices(6, 4, available=4)
    with pytest.raises(ConfigError, match=r"devices=8: only 4 .* device\(s\) here \(allowed 0..4\)"):
        resolve_devices(8, 8, available=4)
    with pytest.raises(ConfigError, match="devices=-1"):
        resolve_devices(2, -1, available=4)
