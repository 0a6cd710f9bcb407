"""Demonstrations: the scripted expert's successful episodes, as an ``.npz`` file with the config
that made them.

    demos = demos.generate(env_cfg, episodes=20, key=jax.random.PRNGKey(0))   # rolled in MJX
    demos.save("demos/dynamic.npz", d)
    d = demos.load("demos/dynamic.npz", env_cfg)                            # checked against env_cfg

The expert (:mod:`netm_jax.expert`) rolls ``episodes`` whole episodes in the MJX env, vmapped;
only those that meet the one success definition (:func:`netm_jax.metrics.is_success`) are kept.
Arrays: ``obs`` (n, T, O), ``action`` (n, T, A) in the environment's units, ``reward`` (n, T),
``next_obs`` (n, T, O); plus ``env_config`` (JSON of the :class:`EnvConfig`), ``episodes_tried``
and ``seed``.

Inside the pipeline the demonstrations are data, not part of any program: :func:`group_demos` flattens
each group's to transitions and pads them to the most the expert's rollout (or the file) could give
(:func:`padded_episodes`), so the programs that read them are the same whatever the expert's successes
and can be compiled before they are known (``netm_jax.precompile``).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import zipfile

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from netm_jax import envs, expert
from netm_jax.envs.config import EnvConfig
from netm_jax.validation import ConfigError

FIELDS = ("obs", "action", "reward", "next_obs")


@dataclasses.dataclass(frozen=True)
class Demos:
    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    env_config: dict
    episodes_tried: int
    seed: int

    @property
    def episodes(self) -> int:
        return self.obs.shape[0]

    @property
    def transitions(self) -> int:
        return self.obs.shape[0] * self.obs.shape[1]


def placeholder(env_cfg: EnvConfig, obs_size: int, episodes: int = 2, tried: int = 0) -> Demos:
    """Zeros of the demonstrations' shape (``episodes`` of the env's length, as if kept of
    ``tried`` rolled: the GAIL pipeline pads to that many): for a program that is only lowered,
    never fed them (``netm_jax.precompile``)."""
    length = env_cfg.episode_length
    obs = np.zeros((episodes, length, obs_size), np.float32)
    return Demos(
        obs,
        np.zeros((episodes, length, env_cfg.action_size), np.float32),
        np.zeros((episodes, length), np.float32),
        obs,
        {},
        max(tried, episodes),
        0,
    )


# generate's results in this process, newest last: (MJX env config, episodes, seed) -> Demos.
_MEMO: dict = {}
_MEMO_SIZE = 8


def generate(env_cfg: EnvConfig, episodes: int = 20, seed: int = 0, env=None) -> Demos:
    """Roll the scripted expert for ``episodes`` episodes in the MJX env; keep the successful ones.

    Raises :class:`ConfigError` when none succeeds (nothing to imitate). Memoised in this process
    per (environment config, episodes, seed), its arrays read-only: the expert and its keys are
    deterministic, and a study or notebook training several NETM runs would otherwise roll and
    compile the same demonstrations again for each (about 30 s a run on a CPU)."""
    return generate_scenarios(env_cfg, (env_cfg.scenario,), episodes, seed, env)[env_cfg.scenario]


def generate_scenarios(env_cfg: EnvConfig, scenarios, episodes: int = 20, seed: int = 0, env=None) -> dict:
    """{scenario: Demos} for each of ``scenarios``, each as :func:`generate` makes it alone (same
    keys, same memo). Those not memoised yet are rolled in one program: the scenarios' episodes
    vmapped together, each reset with its scenario's flag (``env.reset(key, dynamic=...)``, the
    same episode a run of that scenario plays), so a scenario sweep's NETM run compiles the
    expert's rollout once, not once a scenario (on a 2-core CPU the two took 24 s instead of
    39 s). ``env``: any env of ``env_cfg`` (its reset takes the flag)."""
    if episodes < 1:
        raise ConfigError(f"demo episodes={episodes} must be at least 1")
    keys = {sc: (env_cfg.replace(backend="mjx", scenario=sc), episodes, seed) for sc in dict.fromkeys(scenarios)}
    todo = [sc for sc, k in keys.items() if k not in _MEMO]
    if todo:
        for sc, d in _roll(env_cfg, todo, episodes, seed, env).items():
            for a in (d.obs, d.action, d.reward, d.next_obs):
                a.setflags(write=False)
            _MEMO[keys[sc]] = d
    made = {sc: _MEMO[k] for sc, k in keys.items()}
    while len(_MEMO) > _MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    return made


def _roll(env_cfg: EnvConfig, scenarios, episodes: int, seed: int, env=None) -> dict:
    env = envs.from_config(env_cfg.replace(backend="mjx")) if env is None else env
    policy = expert.make_policy(env.cfg)

    def episode(key, dynamic=None):
        def body(state, _):
            action = policy(state.obs)
            nxt = env.step(state, action)
            return nxt, (state.obs, action, nxt.reward, nxt.obs)

        start = env.reset(key) if dynamic is None else env.reset(key, dynamic=dynamic)
        final, (obs, action, reward, next_obs) = jax.lax.scan(body, start, None, length=env.cfg.episode_length)
        return final.metrics["success"], obs, action, reward, next_obs

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    if list(scenarios) == [env.cfg.scenario]:  # the env's own scenario, compiled in
        rolled = [np.asarray(a) for a in jax.jit(jax.vmap(episode))(keys)]
    else:  # every scenario's episodes in one batch, the same keys for each
        flags = np.repeat([sc == "dynamic" for sc in scenarios], episodes)
        rolled = [
            np.asarray(a)
            for a in jax.jit(jax.vmap(episode))(jnp.concatenate([keys] * len(scenarios)), jnp.asarray(flags))
        ]
    made = {}
    for i, sc in enumerate(scenarios):
        success, *arrays = (a[i * episodes : (i + 1) * episodes] for a in rolled)
        keep = success > 0.5
        if not keep.any():
            raise ConfigError(
                f"the scripted expert succeeded in none of {episodes} {sc} episodes: no demonstrations "
                "to imitate (raise the demo episodes, or check the scenario's settings)"
            )
        obs, action, reward, next_obs = (a[keep].astype(np.float32) for a in arrays)
        made[sc] = Demos(obs, action, reward, next_obs, _env_dict(env_cfg.replace(scenario=sc)), episodes, seed)
    return made


def _env_dict(env_cfg: EnvConfig) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(env_cfg)))


def save(path: str, demos: Demos) -> pathlib.Path:
    p = pathlib.Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp.npz")  # written whole, then moved: never a half-written file
    np.savez_compressed(
        tmp,
        **{f: getattr(demos, f) for f in FIELDS},
        env_config=json.dumps(demos.env_config),
        episodes_tried=demos.episodes_tried,
        seed=demos.seed,
    )
    tmp.replace(p)
    return p


# Fields of the environment that change what a demonstration means; the rest (backend, dynamics
# details) may differ between the demos and the run that uses them.
_MUST_MATCH = ("scenario", "obstacle_obs", "episode_length", "n_obstacles", "observed_obstacles")
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(EnvConfig)}  # files written before a field existed


def load(path: str, env_cfg: EnvConfig) -> Demos:
    """Read a demos file and check it fits ``env_cfg``; every problem is one clear ConfigError."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ConfigError(f"gail.demos {path!r}: no such file (make one with `netm-jax demos --out {path}`)")
    if not zipfile.is_zipfile(p):  # else np.load reads a .npy as one array, and anything else as a refused pickle
        raise ConfigError(f"gail.demos {path!r} is not an .npz archive (make one with `netm-jax demos --out {path}`)")
    try:
        with np.load(p, allow_pickle=False) as z:
            missing = [k for k in (*FIELDS, "env_config") if k not in z.files]
            if missing:
                raise ConfigError(f"gail.demos {path!r} is not a demos file: missing {', '.join(missing)}")
            arrays = {k: np.asarray(z[k], np.float32) for k in FIELDS}
            stored = json.loads(str(z["env_config"]))
            tried = int(z["episodes_tried"]) if "episodes_tried" in z.files else -1
            seed = int(z["seed"]) if "seed" in z.files else -1
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise ConfigError(f"gail.demos {path!r} does not read as an .npz file: {err}") from None
    for k in _MUST_MATCH:
        if stored.get(k, _DEFAULTS[k]) != getattr(env_cfg, k):
            raise ConfigError(
                f"gail.demos {path!r} was made with {k}={stored.get(k, _DEFAULTS[k])!r}, "
                f"this run has {k}={getattr(env_cfg, k)!r}"
            )
    n, t = arrays["obs"].shape[:2] if arrays["obs"].ndim == 3 else (0, 0)
    want = {
        "obs": (n, env_cfg.episode_length, env_cfg.observation_size),
        "action": (n, env_cfg.episode_length, env_cfg.action_size),
        "reward": (n, env_cfg.episode_length),
        "next_obs": (n, env_cfg.episode_length, env_cfg.observation_size),
    }
    for k, shape in want.items():
        if arrays[k].shape != shape:
            raise ConfigError(
                f"gail.demos {path!r}: {k} has shape {arrays[k].shape}, this run needs {shape} (episodes, steps, ...)"
            )
    if n == 0:
        raise ConfigError(f"gail.demos {path!r} holds no episodes (zero successful demonstrations)")
    if not all(np.isfinite(a).all() for a in arrays.values()):
        raise ConfigError(f"gail.demos {path!r} holds non-finite values")
    return Demos(**arrays, env_config=stored, episodes_tried=tried, seed=seed)


def _split(n: int, held_out: float):
    """(training, held-out) episodes of ``n`` demonstrations; at least one held out when there are two or more."""
    n_out = 0 if n < 2 else max(1, int(round(held_out * n))) if held_out > 0 else 0
    n_out = min(n_out, n - 1)
    return n - n_out, n_out


def split_demos(demos, held_out: float):
    """(training, held-out) demo episodes; at least one held out when there are two or more."""
    return _split(demos.episodes, held_out)


def padded_episodes(capacity: int, held_out: float):
    """(training, held-out) episodes the padded arrays hold for up to ``capacity`` demonstrations:
    the most :func:`split_demos` gives any count from 1 to ``capacity`` (without a held-out
    episode the held-out arrays are the training ones)."""
    sizes = [_split(n, held_out) for n in range(1, capacity + 1)]
    return max(t for t, _ in sizes), max(o or t for t, o in sizes)


def demo_capacity(demos) -> int:
    """The most episodes ``demos`` could have held: the expert's rollout keeps its successes of
    ``episodes_tried`` episodes; a file's count is its own."""
    return max(demos.episodes, demos.episodes_tried)


@struct.dataclass
class GroupDemos:
    """Each group's training and held-out demonstrations, flattened to transitions and padded
    (leading axis: group; :func:`padded_episodes` of the largest :func:`demo_capacity`, so the
    shapes do not depend on how many of the expert's episodes succeeded); ``*_n``: each group's
    real count. Indexed by a group (``jax.tree.map(lambda x: x[g], gd)``), one agent's, as the
    GAIL state holds it."""

    train_obs: jax.Array  # (G, N, O)
    train_act: jax.Array  # (G, N, A)
    train_n: jax.Array  # (G,) int32
    out_obs: jax.Array
    out_act: jax.Array
    out_n: jax.Array


def group_demos(demos_per_group, held_out: float) -> GroupDemos:
    """Split each group's :class:`Demos` (:func:`split_demos`) and stack them.
    Without a held-out episode the expert accuracy is measured on the training demos (the docs say so)."""
    length = demos_per_group[0].obs.shape[1]
    cap_train, cap_out = (length * e for e in padded_episodes(max(demo_capacity(d) for d in demos_per_group), held_out))
    parts = []
    for d in demos_per_group:
        n_train, n_out = split_demos(d, held_out)

        # episodes, T, ...) -> (episodes * T, ...
        def flat(x):
            return np.asarray(x, np.float32).reshape((-1,) + x.shape[2:])

        tr = (flat(d.obs[:n_train]), flat(d.action[:n_train]))
        parts.append((tr, (flat(d.obs[n_train:]), flat(d.action[n_train:])) if n_out else tr))

    def stack(arrays, n):
        return jnp.asarray(np.stack([np.pad(a, [(0, n - a.shape[0])] + [(0, 0)] * (a.ndim - 1)) for a in arrays]))

    def count(xs):
        return jnp.asarray([x.shape[0] for x in xs], jnp.int32)

    return GroupDemos(
        stack([p[0][0] for p in parts], cap_train),
        stack([p[0][1] for p in parts], cap_train),
        count([p[0][0] for p in parts]),
        stack([p[1][0] for p in parts], cap_out),
        stack([p[1][1] for p in parts], cap_out),
        count([p[1][0] for p in parts]),
    )
