"""How the cubes' region, speed and spawn clearance change the scripted expert's safe rate.

    python -m experiments.cube_region_study --episodes 100

The measurement behind the default cube settings (docs/environment.md): 100 dynamic-scenario
episodes of the expert per variant, kinematic dynamics, the same key for every variant.
"""

from __future__ import annotations

import argparse

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import numpy as np

from netm_jax import envs, expert
from netm_jax.envs.rollout import rollout

FIRST = dict(
    obstacle_low=(0.2, -0.5, 0.05), obstacle_high=(0.8, 0.5, 0.7), obstacle_speed=(0.05, 0.15), obstacle_clearance=0.15
)
VARIANTS = {
    "first choice": FIRST,
    "slower cubes": {**FIRST, "obstacle_speed": (0.02, 0.08)},
    "slower, clearance 0.25 m": {**FIRST, "obstacle_speed": (0.02, 0.08), "obstacle_clearance": 0.25},
    "default (also region x >= 0.35, z <= 0.6)": {},
}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    args = p.parse_args(argv)
    print(f"| variant | accuracy | safe rate | success | episodes with a collision (of {args.episodes}) |")
    print("|---|---|---|---|---|")
    for name, kw in VARIANTS.items():
        env = envs.make("dynamic", "osr", "mjx", dynamics="kinematic", **kw)
        policy = expert.make_policy(env.cfg)
        final, traj = jax.jit(lambda k: rollout(env, policy, k, args.episodes))(jax.random.PRNGKey(0))
        hit = int(np.asarray(traj["collision"]).any(axis=1).sum())
        print(
            f"| {name} | {100 * float(final['accuracy'].mean()):.1f}% | "
            f"{100 * float(final['safe_rate'].mean()):.1f}% | "
            f"{100 * float(final['success'].mean()):.0f}% | {hit} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
