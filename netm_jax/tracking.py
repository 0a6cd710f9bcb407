"""Experiment trackers beside the run folder's own metrics: Weights & Biases, when it is installed.

A tracker gets what TensorBoard gets (each metric's mean over seeds, per episode, as ``mean/<metric>``) plus
each seed's value (``seed<i>/<metric>``), and the run's whole config. ``netm-jax train --wandb`` makes one;
``--wandb offline`` writes under the run folder with no account or network (``wandb sync`` uploads it later).
A resumed run continues the same W&B run (its id is kept in the run folder).
"""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np

from netm_jax.validation import ConfigError

WANDB_MODES = ("online", "offline")
ID_FILE = "wandb_id.txt"


def check_wandb_installed() -> None:
    """Refuse before anything is written when Weights & Biases is missing."""
    if importlib.util.find_spec("wandb") is None:
        raise ConfigError("--wandb needs Weights & Biases: pip install wandb (offline runs need no account)")


class WandbTracker:
    def __init__(self, run_dir: pathlib.Path, config: dict, mode: str, project: str = "netm-jax"):
        import wandb

        from netm_jax.files import write_atomic

        id_file = pathlib.Path(run_dir) / ID_FILE
        if id_file.is_file():
            run_id = id_file.read_text().strip()
        else:
            run_id = wandb.util.generate_id()
            write_atomic(id_file, run_id)
        self.run = wandb.init(
            project=project,
            name=pathlib.Path(run_dir).name,
            id=run_id,
            resume="allow",
            dir=str(run_dir),
            config=config,
            mode=mode,
        )

    def log(self, first_episode: int, arrays: dict) -> None:
        """``arrays``: name -> (seeds, episodes), the rows :class:`netm_jax.logger.RunLogger` writes."""
        n = next(iter(arrays.values())).shape[1]
        for e in range(n):
            row = {f"mean/{k}": float(np.mean(v[:, e])) for k, v in arrays.items()}
            row.update({f"seed{s}/{k}": float(v[s, e]) for k, v in arrays.items() for s in range(v.shape[0])})
            self.run.log(row, step=first_episode + e + 1)

    def close(self) -> None:
        self.run.finish()


def wandb_factory(mode: str):
    """(run_dir, config dict) -> a tracker, for :func:`netm_jax.host_loop.train`'s ``tracker``."""
    check_wandb_installed()
    return lambda run_dir, config: WandbTracker(run_dir, config, mode)
