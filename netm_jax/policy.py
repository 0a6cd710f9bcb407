"""A trained actor outside training: the greedy policy of each seed as NumPy arrays, in one ``.npz``.

    from netm_jax import policy
    pi = policy.load("policy.npz")        # written by `netm-jax export RUN_DIR --out policy.npz`
    action = pi(obs)                      # seed 0's greedy action; pi(obs, seed=3) another seed's

This module needs NumPy only (no JAX, no MuJoCo), so an exported policy runs wherever NumPy does.
The greedy action of both algorithms is ``centre + half * tanh(MLP(obs)[:action_size])``: DDPG's
actor is that MLP, SAC's Gaussian actor puts its mean first (the log-std half is not stored).
"""

from __future__ import annotations

import json
import pathlib
import zipfile
from typing import Any, Sequence

import numpy as np

FORMAT = "netm-jax-policy/1"


def forward(kernels: Sequence[Any], biases: Sequence[Any], centre, half, obs, xp=np):
    """The greedy action for ``obs`` (..., observation_size) through one seed's layers, in the array
    module ``xp`` (NumPy here; ``jax.numpy`` where an evaluation rolls it inside a jitted program)."""
    x = obs
    for i, (w, b) in enumerate(zip(kernels, biases)):
        x = x @ w + b
        if i < len(kernels) - 1:
            x = xp.maximum(x, 0.0)
    return centre + half * xp.tanh(x[..., : centre.shape[-1]])


class Policy:
    """Every seed's greedy actor of one run: ``policy(obs, seed=0) -> action`` (NumPy, float32).

    ``obs`` is one observation (observation_size,) or a batch (n, observation_size), laid out as
    ``observation_layout`` says; the action is the end-effector displacement in metres, inside
    [action_low, action_high]. ``config`` is the run's training config (as ``config.json``), and
    ``seed_groups[i]`` says which scenario and reward seed i was trained on."""

    def __init__(self, kernels, biases, centre, half, meta: dict):
        self.kernels = [np.asarray(k, np.float32) for k in kernels]  # each (seeds, in, out)
        self.biases = [np.asarray(b, np.float32) for b in biases]  # each (seeds, out)
        self.action_centre = np.asarray(centre, np.float32)
        self.action_half = np.asarray(half, np.float32)
        self.meta = meta
        self.seeds = int(self.kernels[0].shape[0])
        self.observation_size = int(self.kernels[0].shape[1])
        self.action_size = int(self.action_centre.shape[0])

    @property
    def config(self) -> dict:
        return self.meta["config"]

    @property
    def algo(self) -> str:
        return self.meta["algo"]

    @property
    def observation_layout(self) -> list:
        """[(name, first index, size), ...] of the observation vector."""
        return [tuple(row) for row in self.meta["observation_layout"]]

    @property
    def seed_groups(self) -> list:
        return self.meta["seed_groups"]

    @property
    def action_low(self) -> np.ndarray:
        return self.action_centre - self.action_half

    @property
    def action_high(self) -> np.ndarray:
        return self.action_centre + self.action_half

    def layers(self, seed: int = 0):
        """(kernels, biases) of one seed."""
        if not 0 <= seed < self.seeds:
            raise ValueError(f"seed must be in [0, {self.seeds - 1}], got {seed}")
        return [k[seed] for k in self.kernels], [b[seed] for b in self.biases]

    def save(self, path) -> pathlib.Path:
        """Write this policy as a file :func:`load` reads; returns the path written (``.npz`` added if missing)."""
        return save(path, self.kernels, self.biases, self.action_centre, self.action_half, self.meta)

    def __call__(self, obs, seed: int = 0) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1:] != (self.observation_size,):
            raise ValueError(
                f"obs must end in the observation size {self.observation_size} (observation_layout), "
                f"got shape {obs.shape}"
            )
        kernels, biases = self.layers(seed)
        return forward(kernels, biases, self.action_centre, self.action_half, obs)

    def __repr__(self):
        return (
            f"Policy({self.algo}, {self.seeds} seeds, obs {self.observation_size} -> action {self.action_size}, "
            f"from {self.meta.get('source', '?')})"
        )


def save(path, kernels, biases, centre, half, meta: dict) -> pathlib.Path:
    """Write a policy file (kernels/biases stacked over seeds); returns the path written."""
    path = pathlib.Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")  # np.savez would add it anyway: name what is written
    arrays = {f"kernel_{i}": np.asarray(k, np.float32) for i, k in enumerate(kernels)}
    arrays.update({f"bias_{i}": np.asarray(b, np.float32) for i, b in enumerate(biases)})
    meta = {"format": FORMAT, **meta}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(
        tmp, action_centre=centre, action_half=half, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays
    )
    tmp.replace(path)  # whole or not at all
    return path


def load(path) -> Policy:
    """The policy written by :func:`save` (``netm-jax export``)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} is not a file (netm-jax export RUN_DIR --out {path} writes one)")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{str(path)!r} is not a netm-jax policy file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(bytes(f["meta"]).decode())
            n = sum(1 for k in f.files if k.startswith("kernel_"))
            kernels = [f[f"kernel_{i}"] for i in range(n)]
            biases = [f[f"bias_{i}"] for i in range(n)]
            centre, half = f["action_centre"], f["action_half"]
    except (KeyError, ValueError, OSError) as err:
        raise ValueError(f"{str(path)!r} is not a netm-jax policy file: {err}") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} has format {meta.get('format')!r}; this netm-jax reads {FORMAT!r}")
    return Policy(kernels, biases, centre, half, meta)
