"""What each obstacle layout asks of a learner, measured without learning (docs/readings.md).

    python -m experiments.scene_statistics --episodes 200 --out experiments/results/scene_statistics

Two scripted policies in the MJX env, kinematic dynamics, the same episodes (one key) for every row:

- ``expert``: the potential-field expert that gives NETM its demonstrations (``netm_jax/expert.py``);
- ``held``: the arm driven straight onto the target by IK and held there (the action is the
  target's offset, clipped to the action box), blind to the cubes: what a policy that only reaches costs.

For each layout (``env.obstacle_layout``) and scenario: the share of steps with the arm within
phi (OSR's range, 0.1 m) of an obstacle and in contact with a cube, accuracy, safe rate, the
episodes with a collision, and success under both ``env.success_rule`` readings. Writes
``scene_statistics.md`` and ``scene_statistics.json`` under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from netm_jax.xla_flags import apply_cpu_flags

apply_cpu_flags()

import jax
import jax.numpy as jnp
import numpy as np

from netm_jax import envs, expert
from netm_jax import metrics as metrics_lib
from netm_jax.envs.config import OBSTACLE_LAYOUTS, SUCCESS_RULES

from experiments.harness import card

POLICIES = ("expert", "held")


def held_policy(cfg):
    low, high = jnp.asarray(cfg.action_low), jnp.asarray(cfg.action_high)
    return lambda obs: jnp.clip(obs[..., 6:9], low, high)  # p_t - p_e: straight onto the target


def measure(layout: str, scenario: str, policy_name: str, episodes: int, seed: int) -> dict:
    env = envs.make(scenario, "osr", "mjx", dynamics="kinematic", obstacle_layout=layout)
    cfg = env.cfg
    policy = expert.make_policy(cfg) if policy_name == "expert" else held_policy(cfg)

    def episode(key):
        def body(state, _):
            state = env.step(state, policy(state.obs))
            info = state.info
            near = info["min_distance"] <= cfg.reward.phi
            cube_contact = (info["min_distance"] <= 0.0) & (info["closest_obstacle"] < cfg.n_obstacles)
            return state, (state.metrics["within"], state.metrics["collision"], near, cube_contact)

        return jax.lax.scan(body, env.reset(key), None, length=cfg.episode_length)[1]

    t0 = time.perf_counter()
    within, collision, near, contact = (
        np.asarray(x) for x in jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(seed), episodes))
    )
    wall = time.perf_counter() - t0
    success = {
        rule: float(
            np.mean(
                metrics_lib.episode_summary(within, collision, np.zeros_like(within), cfg.success_window, rule)[
                    "success"
                ]
            )
        )
        for rule in SUCCESS_RULES
    }
    return {
        "layout": layout,
        "scenario": scenario,
        "policy": policy_name,
        "episodes": episodes,
        "near_phi": float(near.mean()),
        "cube_contact": float(contact.mean()),
        "accuracy": float(within.mean()),
        "safe_rate": float(1.0 - collision.mean()),
        "episodes_with_collision": int(collision.any(axis=1).sum()),
        **{f"success_{rule}": v for rule, v in success.items()},
        "wall_s_incl_compile": wall,
    }


def table(rows) -> str:
    lines = [
        "| layout | scenario | policy | steps within phi | steps in cube contact | accuracy | safe rate | "
        "episodes with a collision | success (hold) | success (hold_to_end) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['layout']} | {r['scenario']} | {r['policy']} | {100 * r['near_phi']:.1f} % | "
            f"{100 * r['cube_contact']:.1f} % | {100 * r['accuracy']:.1f} % | {100 * r['safe_rate']:.2f} % | "
            f"{r['episodes_with_collision']} of {r['episodes']} | {100 * r['success_hold']:.0f} % | "
            f"{100 * r['success_hold_to_end']:.0f} % |"
        )
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--layouts", nargs="+", choices=OBSTACLE_LAYOUTS, default=list(OBSTACLE_LAYOUTS))
    p.add_argument("--out", default="experiments/results/scene_statistics")
    args = p.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for layout in args.layouts:
        for scenario in ("static", "dynamic"):
            for name in POLICIES:
                rows.append(measure(layout, scenario, name, args.episodes, args.seed))
                print(table(rows[-1:]).splitlines()[-1], flush=True)
    md = (
        "# What each obstacle layout asks\n\nMade by `python -m experiments.scene_statistics "
        f"--episodes {args.episodes} --seed {args.seed}` on {card()}: kinematic dynamics, the same "
        f"{args.episodes} episodes for every row.\n\n" + table(rows) + "\n"
    )
    (out / "scene_statistics.md").write_text(md)
    (out / "scene_statistics.json").write_text(json.dumps({"card": card(), "rows": rows}, indent=2))
    print(md)


if __name__ == "__main__":
    main()
