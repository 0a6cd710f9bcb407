"""Load the scene XML and resolve the names the task needs into static index arrays.

The scene is the generated ``mjcf/panda_scene.xml``. Anything the environment needs to know
about it (which geoms are arm capsules, which can reach the table, where the mocap bodies are)
is looked up here once, as NumPy constants, so the jitted step only indexes arrays.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Optional

import mujoco
import numpy as np

from netm_jax.validation import ConfigError

DEFAULT_SCENE = pathlib.Path(__file__).resolve().parents[2] / "mjcf" / "panda_scene.xml"
N_OBSTACLES = 3  # the scene file's cubes: obstacle0-2
N_JOINTS = 7


@dataclasses.dataclass(frozen=True)
class Scene:
    model: mujoco.MjModel
    ee_site: int
    ee_body: int
    capsule_geoms: np.ndarray  # (n_capsules,) arm capsule geom ids
    capsule_radius: np.ndarray
    capsule_half_length: np.ndarray
    box_geoms: np.ndarray  # (n + 1,) the n cubes then the table
    box_half: np.ndarray  # (n + 1, 3)
    pair_mask: np.ndarray  # (n_capsules, n + 1) which capsule-box pairs count
    obstacle_mocap: np.ndarray  # (n,) mocap ids of the cubes
    target_mocap: int
    joint_low: np.ndarray
    joint_high: np.ndarray
    ready_pose: np.ndarray
    ee_rot_ready: np.ndarray  # (3, 3) gripper orientation held as a soft IK objective
    ee_pos_ready: np.ndarray


def _text(model: mujoco.MjModel, name: str) -> str:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if i < 0:
        raise ConfigError(f"scene file lacks <custom><text name={name!r}>; regenerate it with mjcf/build.py")
    adr = model.text_adr[i]
    return model.text_data[adr : adr + model.text_size[i] - 1].decode()


def _id(model, kind, name, path) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise ConfigError(f"scene file {path} has no {kind.name[6:].lower()} named {name!r}")
    return i


def _with_cubes(path: pathlib.Path, n: int) -> mujoco.MjModel:
    """The scene file's model with ``n`` cubes: the last of its own removed, or copies of its last added
    (the same size and look)."""
    spec = mujoco.MjSpec.from_file(str(path))
    last = spec.body(f"obstacle{N_OBSTACLES - 1}")
    if last is None:
        raise ConfigError(f"scene file {path} has no body named 'obstacle{N_OBSTACLES - 1}'")
    for i in range(n, N_OBSTACLES):
        spec.delete(spec.body(f"obstacle{i}"))
    g = last.geoms[0]
    for i in range(N_OBSTACLES, n):
        pos = [last.pos[0] + 0.15, -0.15 + 0.3 * (i - N_OBSTACLES), last.pos[2]]  # each episode sets its own
        body = spec.worldbody.add_body(name=f"obstacle{i}", mocap=True, pos=pos)
        body.add_geom(
            name=f"obstacle{i}", type=g.type, size=g.size, rgba=g.rgba, contype=g.contype, conaffinity=g.conaffinity
        )
    return spec.compile()


def load_scene(path: Optional[str] = None, contacts: bool = False, n_obstacles: int = N_OBSTACLES) -> Scene:
    path = pathlib.Path(path) if path is not None else DEFAULT_SCENE
    if not path.is_file():
        raise ConfigError(f"scene_path={str(path)!r}: no such file (default: {DEFAULT_SCENE})")
    try:
        # The file as it is for its own three cubes, so that the paper's scene is exactly the committed one.
        model = (
            mujoco.MjModel.from_xml_path(str(path)) if n_obstacles == N_OBSTACLES else _with_cubes(path, n_obstacles)
        )
    except ValueError as err:
        message = " ".join(str(err).split())  # MuJoCo's parse error spans lines: one line
        raise ConfigError(f"scene_path={str(path)!r} is not a valid MJCF file: {message}") from None
    if model.nq != N_JOINTS or model.nu != N_JOINTS:
        raise ConfigError(
            f"scene file {path} must have {N_JOINTS} joints and actuators (has nq={model.nq}, nu={model.nu})"
        )
    geom = mujoco.mjtObj.mjOBJ_GEOM
    capsules = np.array(
        [
            g
            for g in range(model.ngeom)
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE and model.geom_bodyid[g] > 0
        ]
    )
    boxes = np.array(
        [_id(model, geom, f"obstacle{i}", path) for i in range(n_obstacles)] + [_id(model, geom, "table", path)]
    )
    table_names = set(_text(model, "table_geoms").split()) - {"none"}
    names = [mujoco.mj_id2name(model, geom, int(g)) for g in capsules]
    unknown = table_names - set(names)
    if unknown:
        raise ConfigError(f"scene file {path}: table_geoms names unknown capsules {sorted(unknown)}")
    mask = np.ones((len(capsules), len(boxes)), bool)
    mask[:, -1] = [n in table_names for n in names]
    obstacle_mocap = np.array(
        [model.body_mocapid[_id(model, mujoco.mjtObj.mjOBJ_BODY, f"obstacle{i}", path)] for i in range(n_obstacles)]
    )
    target_mocap = int(model.body_mocapid[_id(model, mujoco.mjtObj.mjOBJ_BODY, "target", path)])
    ee_site = _id(model, mujoco.mjtObj.mjOBJ_SITE, "ee", path)
    ready = np.array(model.key_qpos[_id(model, mujoco.mjtObj.mjOBJ_KEY, "ready", path)], dtype=np.float64)
    if contacts:
        # Study option: let the arm physically touch the cubes (slow in MJX: capsule-box contacts cap a step's pace).
        model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        model.geom_contype[capsules] = 1
        model.geom_conaffinity[boxes] = 1
    data = mujoco.MjData(model)
    data.qpos[:] = ready
    mujoco.mj_kinematics(model, data)
    return Scene(
        model=model,
        ee_site=ee_site,
        ee_body=int(model.site_bodyid[ee_site]),
        capsule_geoms=capsules,
        capsule_radius=model.geom_size[capsules, 0].copy(),
        capsule_half_length=model.geom_size[capsules, 1].copy(),
        box_geoms=boxes,
        box_half=model.geom_size[boxes].copy(),
        pair_mask=mask,
        obstacle_mocap=obstacle_mocap,
        target_mocap=target_mocap,
        joint_low=model.jnt_range[:, 0].copy(),
        joint_high=model.jnt_range[:, 1].copy(),
        ready_pose=ready,
        ee_rot_ready=data.site_xmat[ee_site].reshape(3, 3).copy(),
        ee_pos_ready=data.site_xpos[ee_site].copy(),
    )
