"""envs/ik_kernel.py: the IK as one kernel. Its arithmetic against ik.dls_update on chain_fk's
frames and against MuJoCo C's mj_kinematics; the kernel (Pallas's interpreter on this CPU) against
its arithmetic under nested vmaps; the env with fk="kernel" against the CPU backend.

The kernel's IK iterations are a loop (its body about 2,000 scalar ops): unrolled, the interpreter
took about 80-100 s to compile four of them on this CPU, the loop about 5 s, so these tests run
the default four iterations."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from netm_jax import envs
from netm_jax.envs import chain_fk, ik, ik_kernel

N = 16  # random joints and targets


@pytest.fixture(scope="module")
def setup():
    env = envs.make("static", "osr", "mjx", dynamics="kinematic", fk="kernel")
    c = env.consts
    plan = ik_kernel.plan(env._chain, env.cfg, c.q_rest, c.q_low, c.q_high, c.rot_des, final_frames=True)
    rng = np.random.default_rng(0)
    q = rng.uniform(env.scene.joint_low, env.scene.joint_high, size=(N, env.scene.model.nq)).astype(np.float32)
    target = rng.uniform([-0.2, -0.6, 0.1], [0.8, 0.6, 0.9], size=(N, 3)).astype(np.float32)
    return env, plan, q, target


def reference(env, q, target, iterations):
    """The XLA path's arithmetic: chain_fk.forward's frames, ik.hinge_jacobian, ik.dls_update."""
    cfg, c, ch = env.cfg, env.consts, env._chain
    for _ in range(iterations):
        f = chain_fk.forward(ch, q)
        jacp, jacr = ik.hinge_jacobian(f.xaxis, f.xanchor, f.site_pos)
        q = ik.dls_update(q, f.site_pos, f.site_mat, jacp, jacr, target, c.rot_des, c.q_rest, c.q_low, c.q_high, cfg)
    return q


def components(plan, q, target):
    """ik_kernel.solve on a batch, one array per component (the kernel's layout), evaluated eagerly."""
    q_out, ee, rot, gpos, gmat = ik_kernel.solve(
        plan, [jnp.asarray(q[:, i]) for i in range(q.shape[1])], [jnp.asarray(target[:, i]) for i in range(3)]
    )

    def stack(xs):
        return np.stack([np.broadcast_to(np.asarray(x), (len(q),)) for x in xs], axis=-1)

    return (
        stack(q_out),
        stack(ee),
        stack(rot).reshape(-1, 3, 3),
        np.stack([stack(v) for v in gpos], 1),
        np.stack([stack(m).reshape(-1, 3, 3) for m in gmat], 1),
    )


def test_arithmetic_equals_dls_update_and_mujoco(setup):
    env, plan, q, target = setup
    q_out, ee, rot, gpos, gmat = components(plan, q, target)
    want = jax.vmap(lambda a, b: reference(env, a, b, plan.iterations))(jnp.asarray(q), jnp.asarray(target))
    np.testing.assert_allclose(q_out, want, atol=2e-5)
    assert np.abs(q_out - q).max() > 0.01  # the IK moved the joints
    m, d, s, caps = env.scene.model, mujoco.MjData(env.scene.model), env.scene.ee_site, env.scene.capsule_geoms
    for i in range(N):  # the frames at the result: MuJoCo C's
        d.qpos[:] = q_out[i]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(ee[i], d.site_xpos[s], atol=2e-6)
        np.testing.assert_allclose(rot[i], d.site_xmat[s].reshape(3, 3), atol=2e-6)
        np.testing.assert_allclose(gpos[i], d.geom_xpos[caps], atol=2e-6)
        np.testing.assert_allclose(gmat[i], d.geom_xmat[caps].reshape(-1, 3, 3), atol=2e-6)


def test_kernel_flattens_nested_vmaps_into_one_launch(setup):
    env, plan, q, target = setup
    fused = ik_kernel.build(plan)  # the default four iterations
    want_q = components(plan, q, target)[0]
    # Two vmap levels (2 x 8), the target shared along the inner one.
    qb = q.reshape(2, 8, -1)
    tb = target.reshape(2, 8, 3)[:, 0]
    nested = jax.vmap(jax.vmap(fused, in_axes=(0, None)), in_axes=(0, 0))
    got_q, frames = jax.jit(nested)(qb, tb)
    want_q_b, want_ee_b, _, _, want_gmat_b = components(plan, q, np.repeat(tb, 8, axis=0))
    np.testing.assert_allclose(np.asarray(got_q).reshape(N, -1), want_q_b, atol=1e-5)
    np.testing.assert_allclose(np.asarray(frames.site_pos).reshape(N, 3), want_ee_b, atol=1e-5)
    np.testing.assert_allclose(np.asarray(frames.geom_mat).reshape(want_gmat_b.shape), want_gmat_b, atol=1e-5)
    assert frames.geom_mat.shape == (2, 8, plan.n_geoms, 3, 3)
    # One launch for the 16 environments of both levels, not a grid axis per vmap.
    # Traced on this CPU host the jaxpr holds one pallas_call for each platform's branch (the interpreter's, Triton's).
    jaxpr = str(jax.make_jaxpr(nested)(qb, tb))
    assert jaxpr.count("pallas_call") == 2 and jaxpr.count("grid=(1,)") == 2
    text = jax.jit(nested).trace(qb, tb).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 1 and "grid_x = 1 : i32" in text
    # Unbatched, one environment, without the frames (physics dynamics: mjx.kinematics after the substeps gives them).
    got1, f1 = jax.jit(ik_kernel.build(dataclasses.replace(plan, final_frames=False)))(q[3], target[3])
    np.testing.assert_allclose(got1, want_q[3], atol=1e-5)
    assert f1 is None


def test_kernel_lowers_to_one_triton_call_for_a_gpu(setup):
    """The GPU path without a GPU: Pallas's Triton lowering runs here (jax lowers for the "cuda"
    platform on a CPU-only install), so an op Triton cannot take fails on this CPU, not on the
    device. 256 environments in two blocks of 128, the default four iterations with the frames.
    The env's form (``interpret`` unset) chooses when lowered: for "cuda" the kernel alone, for
    this CPU the interpreter (its loop over the blocks), never both."""
    env, plan, q, target = setup
    traced = jax.jit(jax.vmap(ik_kernel.build(plan))).trace(jnp.zeros((256, q.shape[1])), jnp.zeros((256, 3)))
    text = traced.lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 1
    assert "grid_x = 2 : i32" in text
    assert "stablehlo.while" not in text  # nothing of the interpreter
    cpu_text = traced.lower().as_text()
    assert "triton" not in cpu_text and "stablehlo.while" in cpu_text
    # The iterations stay a loop inside the kernel (one scan), not four unrolled copies of its body:
    # unrolled, the env step with the kernel did not finish compiling in 3 minutes on an H200.
    kernel_jaxpr = str(
        jax.make_jaxpr(jax.vmap(ik_kernel.build(plan, interpret=False)))(
            jnp.zeros((256, q.shape[1])), jnp.zeros((256, 3))
        )
    )
    assert kernel_jaxpr.count("pallas_call") == 1 and kernel_jaxpr.count("scan[") == 1


@pytest.mark.parametrize("dynamics", ["kinematic", "physics"])
def test_kernel_env_step_matches_cpu(cpu_env_factory, dynamics):
    """fk="kernel" (the kernel in the interpreter on this CPU): the episode equals MuJoCo C's, as
    fk="chain"'s does (test_env_mjx.py). Kinematic: the kernel gives the IK and the step's frames;
    physics: the IK's joints only (no final frames), then the servos' substeps in MJX."""
    kw = dict(dynamics=dynamics, episode_length=10, success_window=2)
    env = envs.make("dynamic", "gsr", "mjx", fk="kernel", **kw)
    assert env._ik_kernel is not None
    if dynamics == "kinematic":
        assert not env._frames_current
    cpu = cpu_env_factory("dynamic", "gsr", **kw)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    key = jax.random.PRNGKey(5)
    s_m, s_c = reset(key), cpu.reset(key)
    for a in np.random.default_rng(2).uniform(-0.1, 0.1, (10, 3)):
        s_m, s_c = step(s_m, jnp.asarray(a)), cpu.step(s_c, a)
        np.testing.assert_allclose(s_m.pipeline_state.task.ee_pos, s_c.pipeline_state.task.ee_pos, atol=1e-4)
        np.testing.assert_allclose(s_m.obs, s_c.obs, atol=1e-4)
        assert abs(float(s_m.reward) - float(s_c.reward)) <= 1e-3 * max(1.0, abs(float(s_c.reward)))
    assert float(s_m.done) == float(s_c.done) == 1.0


def test_fk_choice_is_validated():
    from netm_jax.validation import ConfigError

    with pytest.raises(ConfigError, match="fk"):
        envs.make_config("static", "osr", "mjx", fk="kernels")


def test_kernel_refuses_a_backend_without_triton(setup, monkeypatch):
    """On a host whose JAX backend is neither the CPU nor a GPU (a TPU), fk="kernel" says so at
    build time, naming the field and the way out, instead of failing inside the step's lowering."""
    from netm_jax.validation import ConfigError

    _, plan, _, _ = setup
    monkeypatch.setattr(jax, "default_backend", lambda: "tpu")
    with pytest.raises(ConfigError, match=r"env\.fk='kernel'.*'tpu'.*env\.fk='mjx'"):
        ik_kernel.build(plan)
    ik_kernel.build(plan, interpret=True)  # an explicit choice is the caller's


def test_kernel_refuses_one_iteration_on_a_gpu(setup, monkeypatch):
    """One IK iteration's kernel did not finish compiling on an H200 (the compilers inline a one-trip
    loop): on a GPU host fk="kernel" with env.ik_iterations=1 is refused when the env is built,
    naming both fields; on this CPU (the interpreter) it runs."""
    from netm_jax.validation import ConfigError

    env, _, _, _ = setup
    c = env.consts
    one = dataclasses.replace(env.cfg, ik_iterations=1)
    args = (env._chain, one, c.q_rest, c.q_low, c.q_high, c.rot_des)
    assert ik_kernel.plan(*args, final_frames=False).iterations == 1
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    with pytest.raises(ConfigError, match=r"env\.ik_iterations=1 with env\.fk='kernel'.*>= 2.*env\.fk='mjx'"):
        ik_kernel.plan(*args, final_frames=False)
    assert (
        ik_kernel.plan(env._chain, env.cfg, c.q_rest, c.q_low, c.q_high, c.rot_des, final_frames=True).iterations == 4
    )
