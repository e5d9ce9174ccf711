"""The simulated robot: a 7-DoF arm with Franka FR3 kinematics and a 16-DoF LEAP-like hand.

Paper §IV-A (hardware: Franka FR3 + LEAP hand, three sensed fingertips) and docs/method.md
(23-D state / action: 7 arm joints + 16 hand joints).

Joint order of state and action (23):
  0..6   arm joints ``joint1`` .. ``joint7`` (FR3 modified-DH chain, FR3 limits);
  7..22  hand joints, fingers in LEAP order index, middle, ring, thumb, and per finger
         ``{f}_abd`` (ab/adduction), ``{f}_mcp``, ``{f}_pip``, ``{f}_dip`` (flexion; a
         positive angle closes the finger toward the grasp centre for every finger).

The hand is a claw seen from the palm: index, middle and ring stand side by side on the
palm's +y edge, the thumb opposes them on the -y edge; all fingers point along the palm's
+z (the approach direction). Geometry is primitive (capsules and boxes).

Frames (sites) the sensors and labels rely on:
  ``palm`` palm origin (centre of the palm's contact face, +z = approach direction);
  ``{f}_tip`` fingertip frame (centre of the distal link) for thumb, index, middle, ring;
  ``{f}_pad`` tactile sensor frame for thumb, index, middle: origin at the centre of the gel
  surface, +z the outward pad normal (toward the grasp), +x along the finger (28 mm side),
  +y across it (21 mm side). The gel's collision box ``{f}_gel`` has its contact face
  ``RobotConfig.gel_recess`` behind the site along -z.
Geom groups: 1 = robot (arm and hand); scenes use 0 static, 2 movable, 3 helpers.
Collision bits: hand geoms collide with the scene and objects, never with each other;
arm links do not collide at all (the tasks keep them clear of the scene).

Two arms (Paper §IV "Simulation", the bimanual handover: "two arms with two hands"): the
same MJCF twice, every body, joint, site, geom and actuator name prefixed (``ARM_PREFIXES``:
``a0_``, ``a1_``) by ``prefixed``, each base placed by ``arm_xml``'s ``base_pos`` /
``base_yaw``. The 46-D state / action is arm 0's 23 (``JOINT_NAMES`` order) then arm 1's
(``arm_joint_names``). The two hands never collide with each other (the same bits as one
hand's fingers).
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGERS = ("index", "middle", "ring", "thumb")
FINGER_JOINTS = ("abd", "mcp", "pip", "dip")
HAND_JOINTS = tuple(f"{f}_{j}" for f in FINGERS for j in FINGER_JOINTS)
JOINT_NAMES = ARM_JOINTS + HAND_JOINTS
N_JOINTS = len(JOINT_NAMES)  # 23
TIP_SITES = ("thumb_tip", "index_tip", "middle_tip", "ring_tip")  # format.FINGERTIPS order
PAD_SITES = ("thumb_pad", "index_pad", "middle_pad")  # format.SENSED order
SENSED_TIP_SITES = ("thumb_tip", "index_tip", "middle_tip")
ARM_PREFIXES = ("a0_", "a1_")  # two-arm scenes: arm 0 then arm 1 (the format's arm order)
_NAMED = re.compile(r'\b(name|joint)="([^"]*)"')


def prefixed(xml: str, prefix: str) -> str:
    """``xml`` with every ``name="..."`` and ``joint="..."`` reference prefixed (one arm of a
    two-arm scene); ``prefix`` "" returns ``xml`` unchanged."""
    if not prefix:
        return xml
    return _NAMED.sub(lambda m: f'{m.group(1)}="{prefix}{m.group(2)}"', xml)


def arm_joint_names(arms: int = 1) -> tuple[str, ...]:
    """State / action joint order: ``JOINT_NAMES`` (one arm), or arm 0's 23 then arm 1's, prefixed."""
    if arms == 1:
        return JOINT_NAMES
    return tuple(p + n for p in ARM_PREFIXES[:arms] for n in JOINT_NAMES)


def arm_site_names(names, arms: int = 1) -> list[str]:
    """Site names of every arm in arm order (``TIP_SITES`` -> 4 * arms names, ``PAD_SITES`` -> 3 * arms)."""
    if arms == 1:
        return list(names)
    return [p + n for p in ARM_PREFIXES[:arms] for n in names]

# Franka FR3 modified-DH parameters (a_{i-1}, d_i, alpha_{i-1}) for joints 1..7 and flange.
FR3_MDH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
)
FR3_FLANGE = (0.0, 0.107, 0.0)
FR3_LIMITS = (
    (-2.7437, 2.7437),
    (-1.7837, 1.7837),
    (-2.9007, 2.9007),
    (-3.0421, -0.1518),
    (-2.8065, 2.8065),
    (0.5445, 4.5169),
    (-3.0159, 3.0159),
)
FR3_TORQUE = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


@dataclass
class RobotConfig:
    """Every dimension and gain of the simulated robot."""

    arm_kp: tuple[float, ...] = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)
    arm_kv: tuple[float, ...] = (450.0, 450.0, 350.0, 350.0, 200.0, 200.0, 200.0)
    arm_armature: float = 0.1
    arm_damping: float = 1.0
    arm_link_radius: float = 0.055
    arm_link_mass: float = 2.0
    hand_mount_yaw: float = -np.pi / 4  # palm rotation about the flange z axis
    palm_half: tuple[float, float, float] = (0.05, 0.055, 0.015)
    palm_mass: float = 0.4
    finger_base_y: float = 0.045  # |y| of the finger roots on the palm face
    finger_spacing_x: float = 0.025  # x spacing of index / middle / ring
    link_lengths: tuple[float, float, float] = (0.05, 0.035, 0.032)  # proximal, middle, distal
    link_radius: float = 0.009
    link_mass: float = 0.03
    gel_half: tuple[float, float] = (0.014, 0.0105)  # 28 x 21 mm pad
    gel_thickness: float = 0.006  # collision box thickness
    gel_recess: float = 0.0008  # contact face behind the pad site (object intrudes into the gel)
    # gel compliance: recess + load-dependent penetration give ~1-1.5 mm intrusion at a grip (a local
    # patch, not the whole pad); the pad that carries the most load (the thumb) reads the largest patch
    pad_solref: tuple[float, float] = (0.01, 1.0)
    pad_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    pad_priority: int = 1  # the pad's contact parameters (solref, solimp, friction) win over the touched geom's
    pad_offset: float = 0.0125  # pad site distance from the distal link axis
    pad_along: float = 0.016  # pad centre distance along the distal link
    hand_kp: float = 6.0
    hand_kv: float = 0.15
    hand_force: float = 0.8  # N m actuator force limit per finger joint
    thumb_force_scale: float = 3.0  # gain and force of the lone opposing thumb, which balances the three fingers
    hand_damping: float = 0.05
    hand_armature: float = 0.002
    finger_friction: tuple[float, float, float] = (1.5, 0.02, 0.002)
    pad_condim: int = 6
    abd_range: tuple[float, float] = (-0.35, 0.35)
    mcp_range: tuple[float, float] = (-0.6, 1.8)
    pip_range: tuple[float, float] = (-0.3, 1.8)
    dip_range: tuple[float, float] = (-0.3, 1.6)
    home_arm: tuple[float, ...] = (0.0, -0.5, 0.0, -2.3, 0.0, 1.8, 0.785)
    open_hand: tuple[float, float, float, float] = (0.0, -0.35, 0.1, 0.1)  # per finger abd, mcp, pip, dip


def _f(v) -> str:
    return " ".join(f"{x:.6g}" for x in np.atleast_1d(v))


def _mdh_pos_quat(a: float, d: float, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Child-body pose in the parent frame for one modified-DH row (Craig convention:
    Rot_x(alpha) Trans_x(a) Rot_z(theta) Trans_z(d), the joint being Rot_z)."""
    pos = np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d])
    quat = np.array([np.cos(alpha / 2), np.sin(alpha / 2), 0.0, 0.0])
    return pos, quat


def _finger_xml(name: str, x: float, y: float, z0: float, sensed: bool, cfg: RobotConfig) -> str:
    s = 1.0 if y > 0 else -1.0  # +y fingers curl toward -y; the thumb toward +y
    l1, l2, l3 = cfg.link_lengths
    r = cfg.link_radius
    hand_col = 'contype="2" conaffinity="1" group="1"'
    fr = _f(cfg.finger_friction)
    pad_xy = f"0 0 1 {-s:g} 0 0"  # pad x along the finger, z = (0, -s, 0) toward the grasp
    tip = f'<site name="{name}_tip" pos="0 0 {cfg.pad_along:.6g}" size="0.004" group="3"/>'
    if sensed:
        gel_c = cfg.pad_offset - cfg.gel_recess - cfg.gel_thickness / 2
        pad = (
            f'<site name="{name}_pad" pos="0 {-s * cfg.pad_offset:.6g} {cfg.pad_along:.6g}" xyaxes="{pad_xy}" '
            'size="0.003" group="3"/>'
            f'<geom name="{name}_gel" type="box" pos="0 {-s * gel_c:.6g} {cfg.pad_along:.6g}" xyaxes="{pad_xy}" '
            f'size="{cfg.gel_half[0]:.6g} {cfg.gel_half[1]:.6g} {cfg.gel_thickness / 2:.6g}" mass="0.005" {hand_col} '
            f'condim="{cfg.pad_condim}" friction="{fr}" solref="{_f(cfg.pad_solref)}" solimp="{_f(cfg.pad_solimp)}" '
            f'priority="{cfg.pad_priority:d}" rgba="0.9 0.9 0.95 1"/>'
        )
    else:
        pad = (
            f'<geom name="{name}_tipgeom" type="sphere" pos="0 {-s * 0.003:.6g} {l3:.6g}" size="{r + 0.002:.6g}" '
            'mass="0.005" '
            f'{hand_col} condim="4" friction="{fr}" rgba="0.3 0.3 0.3 1"/>'
        )

    def jnt(j: str, axis: str, rng: tuple[float, float]) -> str:
        return (f'<joint name="{name}_{j}" axis="{axis}" range="{rng[0]:.6g} {rng[1]:.6g}" '
                f'damping="{cfg.hand_damping:.6g}" armature="{cfg.hand_armature:.6g}"/>')

    flex = f"{s:g} 0 0"
    return (
        f'<body name="{name}_prox" pos="{x:.6g} {y:.6g} {z0:.6g}" gravcomp="1">'
        + jnt("abd", "0 1 0", cfg.abd_range) + jnt("mcp", flex, cfg.mcp_range)
        + f'<geom type="capsule" fromto="0 0 0 0 0 {l1:.6g}" size="{r:.6g}" mass="{cfg.link_mass:.6g}" {hand_col} '
          f'friction="{fr}" rgba="0.2 0.2 0.2 1"/>'
        + f'<body name="{name}_mid" pos="0 0 {l1:.6g}" gravcomp="1">' + jnt("pip", flex, cfg.pip_range)
        + f'<geom type="capsule" fromto="0 0 0 0 0 {l2:.6g}" size="{r:.6g}" mass="{cfg.link_mass:.6g}" {hand_col} '
          f'friction="{fr}" rgba="0.2 0.2 0.2 1"/>'
        + f'<body name="{name}_dist" pos="0 0 {l2:.6g}" gravcomp="1">' + jnt("dip", flex, cfg.dip_range)
        + f'<geom type="capsule" fromto="0 0 0 0 0 {l3:.6g}" size="{r * 0.95:.6g}" mass="{cfg.link_mass:.6g}" '
          f'{hand_col} friction="{fr}" rgba="0.25 0.25 0.25 1"/>'
        + tip + pad + "</body></body></body>"
    )


def hand_xml(cfg: RobotConfig) -> str:
    """Palm body (child of the flange) with four fingers; the ``palm`` site is its origin."""
    px, py, pz = cfg.palm_half
    c, s = np.cos(cfg.hand_mount_yaw / 2), np.sin(cfg.hand_mount_yaw / 2)
    z0 = 2 * pz
    fingers = [
        _finger_xml("index", cfg.finger_spacing_x, cfg.finger_base_y, z0, True, cfg),
        _finger_xml("middle", 0.0, cfg.finger_base_y, z0, True, cfg),
        _finger_xml("ring", -cfg.finger_spacing_x, cfg.finger_base_y, z0, False, cfg),
        _finger_xml("thumb", 0.0, -cfg.finger_base_y, z0, True, cfg),
    ]
    return (
        f'<body name="palm_body" quat="{c:.6g} 0 0 {s:.6g}" gravcomp="1">'
        f'<geom name="palm_geom" type="box" pos="0 0 {pz:.6g}" size="{px:.6g} {py:.6g} {pz:.6g}" '
        f'mass="{cfg.palm_mass:.6g}" '
        f'contype="2" conaffinity="1" group="1" rgba="0.15 0.15 0.15 1"/>'
        f'<site name="palm" pos="0 0 {z0:.6g}" size="0.005" group="3"/>'
        + "".join(fingers) + "</body>"
    )


def arm_xml(cfg: RobotConfig, with_hand: bool = True, prefix: str = "", base_pos=None, base_yaw: float = 0.0) -> str:
    """Nested bodies link1..link7 + flange of the FR3 chain, base at the world origin (or, for one
    arm of a two-arm scene, at ``base_pos`` turned ``base_yaw`` about world z, names ``prefix``-ed)."""
    rows = list(FR3_MDH) + [FR3_FLANGE]
    base = "" if base_pos is None else (f' pos="{_f(base_pos)}" quat="{np.cos(base_yaw / 2):.9g} 0 0 '
                                        f'{np.sin(base_yaw / 2):.9g}"')
    out = [f'<body name="link0"{base} gravcomp="1"><geom type="cylinder" size="0.07 0.06" pos="0 0 0.06" '
           'contype="0" conaffinity="0" group="1" mass="4" rgba="0.9 0.9 0.9 1"/>']
    close = ["</body>"]
    for i, (a, d, alpha) in enumerate(rows):
        pos, quat = _mdh_pos_quat(a, d, alpha)
        is_flange = i == len(FR3_MDH)
        name = "flange" if is_flange else f"link{i + 1}"
        out.append(f'<body name="{name}" pos="{_f(pos)}" quat="{_f(quat)}" gravcomp="1">')
        close.append("</body>")
        if is_flange:
            if with_hand:
                out.append(hand_xml(cfg))
            else:  # the IK model: the palm site rigidly on the flange
                c, s = np.cos(cfg.hand_mount_yaw / 2), np.sin(cfg.hand_mount_yaw / 2)
                out.append(f'<body name="palm_body" quat="{c:.6g} 0 0 {s:.6g}"><site name="palm" pos="0 0 '
                           f'{2 * cfg.palm_half[2]:.6g}"/>'
                           '<geom type="sphere" size="0.01" mass="0.1" contype="0" conaffinity="0"/></body>')
            continue
        lo, hi = FR3_LIMITS[i]
        out.append(f'<joint name="joint{i + 1}" axis="0 0 1" range="{lo:.6g} {hi:.6g}" '
                   f'damping="{cfg.arm_damping:.6g}" armature="{cfg.arm_armature:.6g}"/>')
        nxt = _mdh_pos_quat(*rows[i + 1])[0]
        geom = 'contype="0" conaffinity="0" group="1" rgba="0.92 0.92 0.92 1"'
        if np.linalg.norm(nxt) > 1e-6:
            out.append(f'<geom type="capsule" fromto="0 0 0 {_f(nxt)}" '
                       f'size="{cfg.arm_link_radius * (0.8 if i >= 4 else 1.0):.6g}" mass="{cfg.arm_link_mass:.6g}" '
                       f'{geom}/>')
        else:
            out.append(f'<geom type="sphere" size="{cfg.arm_link_radius:.6g}" mass="{cfg.arm_link_mass:.6g}" {geom}/>')
    return prefixed("".join(out) + "".join(reversed(close)), prefix)


def actuators_xml(cfg: RobotConfig, prefixes: tuple[str, ...] = ("",)) -> str:
    """One position actuator per joint, in ``JOINT_NAMES`` order (action index = actuator index);
    for two arms (``prefixes`` = ``ARM_PREFIXES``) arm 0's 23 then arm 1's."""
    if prefixes != ("",):
        inner = actuators_xml(cfg)[len("<actuator>"):-len("</actuator>")]
        return "<actuator>" + "".join(prefixed(inner, p) for p in prefixes) + "</actuator>"
    out = ["<actuator>"]
    for i, name in enumerate(ARM_JOINTS):
        kp, kv, tau = cfg.arm_kp[i], cfg.arm_kv[i], FR3_TORQUE[i]
        lo, hi = FR3_LIMITS[i]
        out.append(f'<general name="a_{name}" joint="{name}" gainprm="{kp:.6g}" biastype="affine" biasprm="0 {-kp:.6g} '
                   f'{-kv:.6g}" '
                   f'ctrlrange="{lo:.6g} {hi:.6g}" forcerange="{-tau:.6g} {tau:.6g}"/>')
    rngs = {"abd": cfg.abd_range, "mcp": cfg.mcp_range, "pip": cfg.pip_range, "dip": cfg.dip_range}
    for name in HAND_JOINTS:
        lo, hi = rngs[name.split("_")[1]]
        scale = cfg.thumb_force_scale if name.startswith("thumb") else 1.0
        kp, kv, tau = cfg.hand_kp * scale, cfg.hand_kv * scale, cfg.hand_force * scale
        out.append(f'<general name="a_{name}" joint="{name}" gainprm="{kp:.6g}" biastype="affine" '
                   f'biasprm="0 {-kp:.6g} {-kv:.6g}" ctrlrange="{lo:.6g} {hi:.6g}" '
                   f'forcerange="{-tau:.6g} {tau:.6g}"/>')
    out.append("</actuator>")
    return "".join(out)


def home_q(cfg: RobotConfig) -> np.ndarray:
    """The 23-D home configuration: arm home, hand open."""
    return np.concatenate([np.asarray(cfg.home_arm, float), np.tile(np.asarray(cfg.open_hand, float), len(FINGERS))])


def ik_model(cfg: RobotConfig) -> mujoco.MjModel:
    """Arm-only model (palm site fixed on the flange) for mink IK of the palm pose."""
    xml = ('<mujoco model="fr3_ik"><compiler angle="radian" autolimits="true"/>'
           f'<worldbody>{arm_xml(cfg, with_hand=False)}</worldbody></mujoco>')
    return mujoco.MjModel.from_xml_string(xml)


def joint_qpos_indices(model: mujoco.MjModel, names=JOINT_NAMES) -> np.ndarray:
    """qpos addresses of the named hinge joints."""
    return np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names])


def joint_dof_indices(model: mujoco.MjModel, names=JOINT_NAMES) -> np.ndarray:
    """qvel addresses of the named hinge joints."""
    return np.array([model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names])


def site_pose(data: mujoco.MjData, site_id: int) -> np.ndarray:
    """4x4 world pose of a site."""
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site_id].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site_id]
    return T
