"""The measurements behind the GAIL generator's defaults (docs/netm.md), on whatever device jax finds.

    python -m experiments.generator_warm_start --out experiments/results/generator_warm_start/generator_warm_start.json

1. ``bc``: success of the behaviour-cloned actor (greedy and sampled, 20 episodes) against the
   number of scripted-expert episodes rolled for the demonstrations (20, 200), for DDPG and SAC,
   and for SAC with the spread's likelihood weighted 1 instead of ``sac.BC_STD_WEIGHT``.
2. ``release``: the generator's success per GAIL round (8 environments, actor held for 300
   updates, i.e. three rounds) against its actor learning rate once released, no anchor.
3. ``anchor``: the same with the behaviour-cloning anchor (``gail.generator_bc_lr``) on and off
   and the generator's starting temperature (``gail.generator_init_alpha``) at 1 and 0.01,
   16 environments (the default), 20 rounds.

Static scenario for (1), dynamic for (2), kinematic dynamics, OSR. Prints and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import agents, envs
from netm_jax.gail import demos
from netm_jax.gail import pipeline as gail_pipeline
from netm_jax.gail.config import GailConfig
from netm_jax.agents import sac
from netm_jax.agents.base import Transition
from netm_jax.agents.config import AgentConfig
from netm_jax.envs.rollout import rollout
from netm_jax.replay import ring_buffer


def cloned_success(env, d, algo: str) -> dict:
    # The generator of this algorithm (the default generator is SAC whatever the learner), 2000 BC steps.
    pipe = gail_pipeline.make(GailConfig(generator_algo=algo), AgentConfig(algo=algo), env, d)
    gs = jax.jit(pipe.init)(jax.random.PRNGKey(0))
    agent = agents.get(algo)
    out = {}
    for explore in (False, True):

        def policy(o):
            return agent.act(gs.generator, o, jax.random.PRNGKey(1), explore)

        final, _ = jax.jit(lambda k: rollout(env, policy, k, 20))(jax.random.PRNGKey(3))
        out["sampled" if explore else "greedy"] = float(final["success"].mean())
    return out


def bc_study() -> list:
    env = envs.make("static", "osr", "mjx", dynamics="kinematic")
    rows = []
    for episodes in (20, 200):
        d = demos.generate(env.cfg, episodes, 0, env)
        for algo in ("ddpg", "sac"):
            rows.append(
                {
                    "demo_episodes": episodes,
                    "kept": d.episodes,
                    "algo": algo,
                    "std_weight": sac.BC_STD_WEIGHT if algo == "sac" else None,
                    **cloned_success(env, d, algo),
                }
            )
            print(rows[-1], flush=True)
        if episodes == 200:
            default, sac.BC_STD_WEIGHT = sac.BC_STD_WEIGHT, 1.0
            try:
                rows.append(
                    {
                        "demo_episodes": episodes,
                        "kept": d.episodes,
                        "algo": "sac",
                        "std_weight": 1.0,
                        **cloned_success(env, d, "sac"),
                    }
                )
            finally:
                sac.BC_STD_WEIGHT = default
            print(rows[-1], flush=True)
    return rows


def release_study(
    rounds: int = 12, num_envs: int = 8, variants=((1.5e-4, 0.0, 1.0), (1e-5, 0.0, 1.0), (1e-6, 0.0, 1.0))
) -> list:
    """Success per round for each (generator_actor_lr, generator_bc_lr, generator_init_alpha) in ``variants``."""
    env = envs.make("dynamic", "osr", "mjx", dynamics="kinematic")
    d = demos.generate(env.cfg, 200, 0, env)
    obs = jnp.zeros(env.observation_size)
    pool = ring_buffer.init(100_000, Transition(obs, jnp.zeros(3), jnp.zeros(()), obs, jnp.zeros(())))
    rows = []
    for lr, bc_lr, alpha in variants:
        cfg = GailConfig(
            num_envs=num_envs,
            generator_actor_delay=300,
            generator_actor_lr=lr,
            generator_bc_lr=bc_lr,
            generator_init_alpha=alpha,
        )
        pipe = gail_pipeline.make(cfg, AgentConfig(algo="sac"), env, d)

        def run(gs, pool):
            def one(c, _):
                gs, pool = pipe.round(*c)
                return (gs, pool), gs.stats["generator_success"]

            return jax.lax.scan(one, (gs, pool), None, length=rounds)

        gs = jax.jit(pipe.init)(jax.random.PRNGKey(0))
        _, success = jax.jit(run)(gs, pool)
        success = np.asarray(success)
        rows.append(
            {
                "generator_actor_lr": lr,
                "generator_bc_lr": bc_lr,
                "generator_init_alpha": alpha,
                "num_envs": num_envs,
                "actor_held_rounds": 3,
                "success_by_round": success.round(3).tolist(),
                "success_after_release": float(success[3:].mean()),
            }
        )
        print(rows[-1], flush=True)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--studies", nargs="+", default=["bc", "release"], choices=["bc", "release", "anchor"])
    p.add_argument("--out", default="experiments/results/generator_warm_start/generator_warm_start.json")
    args = p.parse_args(argv)
    device = jax.devices()[0]
    result = {"device": getattr(device, "device_kind", device.platform), "jax": jax.__version__}
    if "bc" in args.studies:
        result["bc"] = bc_study()
    if "release" in args.studies:
        result["release"] = release_study()
    if "anchor" in args.studies:
        result["anchor"] = release_study(
            20,
            16,
            ((1.5e-4, 0.0, 1.0), (1.5e-4, 0.0, 0.01), (1.5e-4, 1e-4, 0.01), (1e-6, 1e-4, 0.01), (1.5e-4, 1e-3, 0.01)),
        )
    path = pathlib.Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    earlier = json.loads(path.read_text()) if path.is_file() else {}  # the studies not rerun stay
    path.write_text(json.dumps({**earlier, **result}, indent=2))


if __name__ == "__main__":
    main()
