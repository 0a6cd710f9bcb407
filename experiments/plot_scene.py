"""Draw the scene in 3D (arm capsules at the ready pose, cubes, table top, target, workspace box).

python -m experiments.plot_scene --out docs/scene.png
"""

from __future__ import annotations

import argparse
import itertools

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from netm_jax import envs
from netm_jax.envs import distance


def _box_edges(ax, lo, hi, **kw):
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    for a, b in itertools.combinations(range(8), 2):
        if np.sum(corners[a] != corners[b]) == 1:
            ax.plot(*zip(corners[a], corners[b]), **kw)


def _capsule(ax, p0, p1, r, color):
    axis = p1 - p0
    length = np.linalg.norm(axis)
    z = axis / length if length > 1e-9 else np.array([0, 0, 1.0])
    x = np.cross(z, [1, 0, 0] if abs(z[0]) < 0.9 else [0, 1, 0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(-0.5, length + 0.5 * 0, 2))
    for t0, t1 in [(0, length)]:
        tt = np.linspace(t0, t1, 2)[:, None]
        ang = np.linspace(0, 2 * np.pi, 16)[None]
        pts = (
            p0[:, None, None]
            + z[:, None, None] * tt
            + r * (x[:, None, None] * np.cos(ang) + y[:, None, None] * np.sin(ang))
        )
        ax.plot_surface(pts[0], pts[1], pts[2], color=color, alpha=0.5, linewidth=0)
    for c in (p0, p1):
        uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 12), np.linspace(0, np.pi, 8))
        ax.plot_surface(
            c[0] + r * np.cos(uu) * np.sin(vv),
            c[1] + r * np.sin(uu) * np.sin(vv),
            c[2] + r * np.cos(vv),
            color=color,
            alpha=0.5,
            linewidth=0,
        )


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="docs/scene.png")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    env = envs.make("dynamic", "gsr", "cpu")
    s = env.reset(jax.random.PRNGKey(args.seed))
    d, sc = env.data, env.scene
    caps = sc.capsule_geoms
    p0, p1 = distance.capsule_endpoints(d.geom_xpos[caps], d.geom_xmat[caps].reshape(-1, 3, 3), sc.capsule_half_length)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for a, b, r in zip(np.asarray(p0), np.asarray(p1), sc.capsule_radius):
        _capsule(ax, a, b, r, "0.6")
    m = s.pipeline_state.task.motion
    h = sc.box_half[0]
    for c in np.asarray(m.obstacle_pos):
        _box_edges(ax, c - h, c + h, color="tab:red", lw=1.5)
    t = np.asarray(m.target_pos)
    ax.scatter(*t, color="tab:green", s=80, label="target")
    cfg = env.cfg
    _box_edges(ax, cfg.workspace_low, cfg.workspace_high, color="tab:blue", lw=0.6, ls="--")
    _box_edges(ax, cfg.obstacle_low, cfg.obstacle_high, color="tab:red", lw=0.4, ls=":")
    xx, yy = np.meshgrid([-0.3, 1.0], [-0.7, 0.7])
    ax.plot_surface(xx, yy, np.zeros_like(xx), color="tan", alpha=0.3)
    ax.set_xlim(-0.3, 1.0), ax.set_ylim(-0.65, 0.65), ax.set_zlim(0, 1.1)
    ax.set_box_aspect((1.3, 1.3, 1.1))
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.set_title(
        "Panda capsules (ready pose), cubes (red), target (green),\nworkspace box (blue dashes), cube region (red dots)"
    )
    ax.view_init(elev=22, azim=-60)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
