"""Build the Panda obstacle scene (``mjcf/panda_scene.xml``) from example-robot-data's URDF.

Why generated, not hand-written: the kinematics and inertia must be exactly the Panda's, and the
collision capsules must be exactly the URDF's cylinder-plus-two-spheres groups. Regenerating from
the package keeps that true; ``--check`` tells CI whether the committed XML is stale.

Usage::

    python mjcf/build.py            # write mjcf/panda_scene.xml
    python mjcf/build.py --check    # exit 1 if the committed file differs from a fresh build

example-robot-data is needed only here, at build time; the library reads the committed XML.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import xml.etree.ElementTree as ET

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
OUTPUT = HERE / "panda_scene.xml"

# Scene constants. Each is explained in docs/environment.md.
TIMESTEP = 0.005  # physics substep (s); ctrl_dt = 0.05 s is 10 substeps
SERVO_OMEGA = 100.0  # servo natural frequency (rad/s): ~95% of a step reached in 0.05 s
ARMATURE = 0.1  # rotor inertia added to every joint (kg m^2), as on the real Panda's drives
FINGER_OPENING = 0.0  # fingers are fixed (welded) at this opening (m per finger)
READY_POSE = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)
TABLE_HALF = (0.85, 0.8, 0.025)  # table box half sizes (m); top face at z = 0
TABLE_CENTER = (0.35, 0.0, -0.025)
CUBE_HALF = 0.05  # obstacle cube half size (m)
TARGET_RADIUS = 0.025  # target sphere radius (m), visual only
TABLE_REACH_MARGIN = 0.05  # a capsule "can reach the table" if it gets this close to it (m)
TABLE_REACH_SAMPLES = 20000  # random joint configurations used to decide that


def find_urdf() -> pathlib.Path:
    """Locate panda_collision.urdf inside the installed example-robot-data (a cmeel package)."""
    import site

    roots = [pathlib.Path(p) for p in site.getsitepackages() + [site.getusersitepackages()]]
    for root in roots:
        cand = root / "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda_collision.urdf"
        if cand.exists():
            return cand
    raise SystemExit(
        "mjcf/build.py: example-robot-data is not installed (pip install example-robot-data); "
        "it provides panda_description/urdf/panda_collision.urdf"
    )


def rpy_to_quat(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw to a MuJoCo (w, x, y, z) quaternion."""
    r, p, y = rpy
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def _vec(text: str | None, n: int = 3) -> tuple[float, ...]:
    if text is None:
        return (0.0,) * n
    vals = tuple(float(v) for v in text.split())
    assert len(vals) == n, text
    return vals


def _fmt(values) -> str:
    out = []
    for v in np.asarray(values, dtype=float).ravel():
        s = f"{v:.6g}"
        out.append("0" if s in ("-0", "0") else s)
    return " ".join(out)


def link_capsules(link: ET.Element) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Each URDF cylinder followed by two spheres of its radius becomes one capsule.

    The capsule's segment runs between the two sphere centres; we check that it agrees with the
    cylinder (same length, same midpoint) so a changed URDF fails loudly instead of silently.
    """
    shapes = []
    for col in link.findall("collision"):
        geom = col.find("geometry")[0]
        origin = col.find("origin")
        xyz = np.array(_vec(origin.get("xyz") if origin is not None else None))
        shapes.append((geom.tag, float(geom.get("radius")), float(geom.get("length") or 0.0), xyz))
    capsules = []
    i = 0
    while i < len(shapes):
        tag, radius, length, centre = shapes[i]
        if tag != "cylinder" or i + 2 >= len(shapes):
            raise SystemExit(f"unexpected collision layout in {link.get('name')}: {shapes}")
        s1, s2 = shapes[i + 1], shapes[i + 2]
        if s1[0] != "sphere" or s2[0] != "sphere" or not (s1[1] == s2[1] == radius):
            raise SystemExit(f"{link.get('name')}: cylinder not followed by two spheres of its radius")
        p0, p1 = s1[3], s2[3]
        if abs(np.linalg.norm(p1 - p0) - length) > 1e-3 or np.linalg.norm((p0 + p1) / 2 - centre) > 1e-3:
            raise SystemExit(f"{link.get('name')}: sphere centres disagree with the cylinder")
        capsules.append((p0, p1, radius))
        i += 3
    return capsules


def parse_urdf(path: pathlib.Path):
    root = ET.parse(path).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {}
    for j in root.findall("joint"):
        origin = j.find("origin")
        lim = j.find("limit")
        joints[j.find("child").get("link")] = dict(
            name=j.get("name"),
            type=j.get("type"),
            parent=j.find("parent").get("link"),
            xyz=_vec(origin.get("xyz")),
            rpy=_vec(origin.get("rpy")),
            axis=_vec(j.find("axis").get("xyz")) if j.find("axis") is not None else None,
            range=(float(lim.get("lower")), float(lim.get("upper"))) if lim is not None else None,
        )
    return links, joints


def inertial_xml(link: ET.Element) -> str:
    inert = link.find("inertial")
    if inert is None:
        return ""
    origin = inert.find("origin")
    pos = _vec(origin.get("xyz") if origin is not None else None)
    rpy = _vec(origin.get("rpy") if origin is not None else None)
    assert max(abs(v) for v in rpy) < 1e-9, "rotated inertial frames are not expected"
    i = inert.find("inertia").attrib
    full = [float(i[k]) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
    mass = float(inert.find("mass").get("value"))
    if mass <= 0.0:
        return ""  # massless frames (link8, the TCP) carry no inertial element
    return f'<inertial pos="{_fmt(pos)}" mass="{mass:.6g}" fullinertia="{_fmt(full)}"/>'


def body_xml(name: str, links, joints, children, depth: int, capsule_names: list[str]) -> str:
    ind = "  " * depth
    link = links[name]
    lines = []
    joint = joints.get(name)
    attrs = f'name="{name}"'
    if joint is not None:
        xyz = list(joint["xyz"])
        if joint["type"] == "prismatic":
            # Fingers are welded: shift the body along its axis by the fixed opening.
            xyz = list(np.array(xyz) + FINGER_OPENING * np.array(joint["axis"]))
        attrs += f' pos="{_fmt(xyz)}"'
        if max(abs(v) for v in joint["rpy"]) > 0:
            attrs += f' quat="{_fmt(rpy_to_quat(joint["rpy"]))}"'
    attrs += ' gravcomp="1"' if name != "panda_link0" else ""
    lines.append(f"{ind}<body {attrs}>")
    inner = ind + "  "
    inertial = inertial_xml(link)
    if inertial:
        lines.append(inner + inertial)
    if joint is not None and joint["type"] == "revolute":
        lo, hi = joint["range"]
        lines.append(f'{inner}<joint name="{joint["name"]}" axis="{_fmt(joint["axis"])}" range="{lo:.6g} {hi:.6g}"/>')
    for k, (p0, p1, r) in enumerate(link_capsules(link)):
        gname = f"{name.replace('panda_', '')}_c{k}"
        capsule_names.append(gname)
        lines.append(
            f'{inner}<geom name="{gname}" class="arm" fromto="{_fmt(np.concatenate([p0, p1]))}" size="{r:.6g}"/>'
        )
    if name == "panda_hand_tcp":
        # End-effector site at the tool centre point (between the fingertips).
        lines.append(f'{inner}<site name="ee" size="0.01" rgba="1 0.5 0 1"/>')
    for child in children.get(name, []):
        lines.append(body_xml(child, links, joints, children, depth + 1, capsule_names))
    lines.append(f"{ind}</body>")
    return "\n".join(lines)


def generate_xml(
    table_geoms: str = "", kp: np.ndarray | None = None, kv: np.ndarray | None = None
) -> tuple[str, list[str]]:
    urdf = find_urdf()
    links, joints = parse_urdf(urdf)
    children: dict[str, list[str]] = {}
    for child, j in joints.items():
        children.setdefault(j["parent"], []).append(child)
    capsule_names: list[str] = []
    arm = body_xml("panda_link0", links, joints, children, 2, capsule_names)
    kp = np.full(7, 1000.0) if kp is None else kp
    kv = np.full(7, 100.0) if kv is None else kv
    actuators = []
    for i in range(7):
        lo, hi = joints[f"panda_link{i + 1}"]["range"]
        actuators.append(
            f'    <position name="act{i + 1}" joint="panda_joint{i + 1}" kp="{kp[i]:.6g}" kv="{kv[i]:.6g}" '
            f'ctrlrange="{lo:.6g} {hi:.6g}"/>'
        )
    cubes = "\n".join(
        f'    <body name="obstacle{i}" mocap="true" pos="{0.5} {-0.3 + 0.3 * i} 0.3">\n'
        f'      <geom name="obstacle{i}" class="obstacle" type="box" size="{CUBE_HALF} {CUBE_HALF} {CUBE_HALF}"/>\n'
        f"    </body>"
        for i in range(3)
    )
    table = (
        f'<geom name="table" type="box" pos="{_fmt(TABLE_CENTER)}" size="{_fmt(TABLE_HALF)}" '
        'contype="0" conaffinity="0" rgba="0.6 0.45 0.3 1"/>'
    )
    xml = f"""<!-- GENERATED by mjcf/build.py from example-robot-data's panda_collision.urdf. Do not edit;
     change mjcf/build.py and rerun it (python mjcf/build.py; --check verifies). -->
<mujoco model="netm_panda_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" iterations="1" ls_iterations="4">
    <!-- No contacts and no limit constraints: the arm is collision-checked analytically
         (netm_jax/envs/distance.py), and the IK keeps joint targets inside their ranges. -->
    <flag contact="disable" limit="disable"/>
  </option>
  <custom>
    <text name="table_geoms" data="{table_geoms or "none"}"/>
    <numeric name="ready_pose" data="{_fmt(READY_POSE)}"/>
  </custom>
  <default>
    <joint armature="{ARMATURE}" damping="0"/>
    <default class="arm">
      <geom type="capsule" contype="0" conaffinity="0" rgba="0.9 0.9 0.95 1"/>
    </default>
    <default class="obstacle">
      <geom contype="0" conaffinity="0" rgba="0.85 0.2 0.2 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    {table}
{arm}
{cubes}
    <body name="target" mocap="true" pos="0.45 0 0.35">
      <geom name="target" type="sphere" size="{TARGET_RADIUS}" contype="0" conaffinity="0" rgba="0.1 0.8 0.1 0.6"/>
    </body>
  </worldbody>
  <actuator>
{chr(10).join(actuators)}
  </actuator>
  <keyframe>
    <key name="ready" qpos="{_fmt(READY_POSE)}" ctrl="{_fmt(READY_POSE)}"/>
  </keyframe>
</mujoco>
"""
    return xml, capsule_names


def servo_gains(model) -> tuple[np.ndarray, np.ndarray]:
    """Critically damped position servos: kp = M_ii w^2, kv = 2 M_ii w at the ready pose."""
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:7] = READY_POSE
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    m_ii = np.diag(full)[:7]
    return m_ii * SERVO_OMEGA**2, 2.0 * m_ii * SERVO_OMEGA


def table_reaching_geoms(model, capsule_names: list[str]) -> list[str]:
    """Capsules that come within TABLE_REACH_MARGIN of the table top over random configurations.

    The links fixed near the base (link0, link1) always touch or sit in the table and would make
    every step a collision; the others are checked against the table only if they can reach it.
    """
    import mujoco

    rng = np.random.default_rng(0)
    data = mujoco.MjData(model)
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in capsule_names]
    min_h = np.full(len(ids), np.inf)
    for _ in range(TABLE_REACH_SAMPLES):
        data.qpos[:7] = rng.uniform(lo, hi)
        mujoco.mj_kinematics(model, data)
        for k, g in enumerate(ids):
            half = model.geom_size[g, 1]
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2]
            lowest = data.geom_xpos[g, 2] - abs(axis[2]) * half - model.geom_size[g, 0]
            min_h[k] = min(min_h[k], lowest)
    base = {n for n in capsule_names if n.startswith(("link0", "link1_"))}
    return [n for n, h in zip(capsule_names, min_h) if h < TABLE_REACH_MARGIN and n not in base]


def build() -> str:
    import mujoco

    xml, capsule_names = generate_xml()
    model = mujoco.MjModel.from_xml_string(xml)
    kp, kv = servo_gains(model)
    table = table_reaching_geoms(model, capsule_names)
    xml, _ = generate_xml(" ".join(table), kp, kv)
    mujoco.MjModel.from_xml_string(xml)  # must compile
    return xml


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if panda_scene.xml is stale")
    args = parser.parse_args(argv)
    xml = build()
    if args.check:
        current = OUTPUT.read_text() if OUTPUT.exists() else ""
        if current != xml:
            print(f"{OUTPUT} is out of date: run python mjcf/build.py", file=sys.stderr)
            return 1
        print(f"{OUTPUT} is up to date")
        return 0
    OUTPUT.write_text(xml)
    print(f"wrote {OUTPUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
