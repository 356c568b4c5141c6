"""UR5 + suction-tool model files, built from the installed ``example-robot-data`` package.

The UR5 description ships with ``package://`` mesh paths and no end effector. This module:

- finds it under ``site-packages/cmeel.prefix/share/example-robot-data`` (no network, no loader
  package needed),
- resolves ``package://`` paths to absolute file paths and uses the STL meshes as visuals (pybullet
  loads the .dae visuals in ~260 ms against ~7 ms for the STL),
- drops the ROS/Gazebo-only elements, the ``world``/``ee_link`` helper links,
- adds a project-modelled suction tool: a cylinder fixed to the flange (``tool0``) whose link frame
  ``suction_tip`` sits at the cylinder's tip, z axis pointing out of the flange (so it points down
  when the arm reaches down),
- writes the result to a cache folder under ``tempfile.gettempdir()`` (never into the repo), keyed by
  a hash of the inputs, and
- writes a MuJoCo-loadable MJCF (for mink) without visuals, with STL collision meshes, and the tool
  frame as an explicit site ``suction_tip`` on ``wrist_3_link`` (MuJoCo fuses fixed links away).
"""

from __future__ import annotations

import hashlib
import os
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from doremi_bt.errors import WorldError

__all__ = [
    "ARM_JOINT_NAMES",
    "TOOL_FRAME",
    "TOOL_LENGTH_M",
    "TOOL_RADIUS_M",
    "RobotAssets",
    "example_robot_data_root",
    "tool_offset_from_wrist3",
    "ur5_assets",
]

ARM_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
TOOL_FRAME = "suction_tip"  # link (URDF/pinocchio/pybullet) and site (MuJoCo) name of the tool tip
TOOL_LENGTH_M = 0.08  # [m] flange to suction tip
TOOL_RADIUS_M = 0.012  # [m]
TOOL_MASS_KG = 0.05  # [kg]

_FLANGE_OFFSET_M = 0.0823  # [m] wrist_3_link origin to flange (tool0), along wrist_3 +y (from the URDF)
_SOURCE_URDF = "robots/ur_description/urdf/ur5_joint_limited_robot.urdf"  # ±π on every joint
_PACKAGE_PREFIX = "package://example-robot-data/"


@dataclass(frozen=True)
class RobotAssets:
    """Paths of the processed model files (all absolute, in the cache folder)."""

    urdf_path: Path  # pybullet + pinocchio: UR5 with suction tool, absolute mesh paths
    mjcf_path: Path  # MuJoCo/mink: collision-only model with a ``suction_tip`` site
    tool_frame: str  # name of the tool-tip link / site
    joint_names: tuple[str, ...]  # the six arm joints, base to wrist


def example_robot_data_root() -> Path:
    """The ``share/example-robot-data`` folder of the installed PyPI package."""
    candidates = []
    for key in ("purelib", "platlib"):
        base = Path(sysconfig.get_paths()[key])
        candidates.append(base / "cmeel.prefix" / "share" / "example-robot-data")
    for root in candidates:
        if (root / _SOURCE_URDF).is_file():
            return root
    raise WorldError(
        f"example-robot-data UR5 description not found; looked for {_SOURCE_URDF} under "
        f"{[str(c) for c in candidates]}. Install it with `pip install example-robot-data==6.0.0`."
    )


def tool_offset_from_wrist3() -> tuple[np.ndarray, np.ndarray]:
    """Pose of the tool tip in the ``wrist_3_link`` frame: (position [m], rotation 3x3)."""
    position = np.array([0.0, _FLANGE_OFFSET_M + TOOL_LENGTH_M, 0.0])
    # Rx(-pi/2): tool z = wrist_3 +y (out of the flange), as tool0 in the UR description.
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    return position, rotation


def _resolve_package_paths(robot: ET.Element, root: Path) -> None:
    for mesh in robot.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith(_PACKAGE_PREFIX):
            path = root / filename[len(_PACKAGE_PREFIX) :]
            if not path.is_file():
                raise WorldError(f"mesh {filename!r} resolves to {path}, which does not exist")
            mesh.set("filename", str(path))


def _strip_helpers(robot: ET.Element) -> None:
    """Remove ROS-only elements and the helper links that carry nothing a simulator needs."""
    drop = {
        "gazebo": None,  # None: every element with this tag
        "transmission": None,
        "link": {"world", "ee_link"},
        "joint": {"world_joint", "ee_fixed_joint"},
    }
    for child in list(robot):
        if child.tag in drop and (drop[child.tag] is None or child.get("name") in (drop[child.tag] or ())):
            robot.remove(child)


def _stl_visuals(robot: ET.Element) -> None:
    """Use the STL collision meshes as visuals too: pybullet loads the .dae visuals ~35x slower."""
    for link in robot.iter("link"):
        for visual in link.findall("visual"):
            for mesh in visual.iter("mesh"):
                filename = mesh.get("filename", "")
                mesh.set("filename", filename.replace("/visual/", "/collision/").replace(".dae", ".stl"))
            if visual.find("material") is None:
                material = ET.SubElement(visual, "material", name="ur_grey_blue")
                ET.SubElement(material, "color", rgba="0.55 0.62 0.72 1")


def _add_suction_tool(robot: ET.Element) -> None:
    link = ET.SubElement(robot, "link", name=TOOL_FRAME)
    geom_origin = {"xyz": f"0 0 {-TOOL_LENGTH_M / 2:.6f}", "rpy": "0 0 0"}
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", geom_origin)
    ET.SubElement(
        ET.SubElement(visual, "geometry"), "cylinder", radius=str(TOOL_RADIUS_M), length=str(TOOL_LENGTH_M)
    )
    material = ET.SubElement(visual, "material", name="suction_grey")
    ET.SubElement(material, "color", rgba="0.25 0.25 0.28 1")
    collision = ET.SubElement(link, "collision")
    ET.SubElement(collision, "origin", geom_origin)
    ET.SubElement(
        ET.SubElement(collision, "geometry"),
        "cylinder",
        radius=str(TOOL_RADIUS_M),
        length=str(TOOL_LENGTH_M),
    )
    inertial = ET.SubElement(link, "inertial")
    # Inertial frame at the link frame: pybullet constraint frames are given in the inertial frame.
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=str(TOOL_MASS_KG))
    ET.SubElement(inertial, "inertia", ixx="1e-4", ixy="0", ixz="0", iyy="1e-4", iyz="0", izz="1e-5")
    joint = ET.SubElement(robot, "joint", name="suction_tool_joint", type="fixed")
    ET.SubElement(joint, "parent", link="wrist_3_link")
    ET.SubElement(joint, "child", link=TOOL_FRAME)
    ET.SubElement(
        joint, "origin", xyz=f"0 {_FLANGE_OFFSET_M + TOOL_LENGTH_M:.6f} 0", rpy="-1.5707963267949 0 0"
    )


def _mujoco_urdf(robot: ET.Element) -> ET.Element:
    """Collision-only copy (MuJoCo cannot read the .dae visuals) with a compiler hint."""
    mj = ET.fromstring(ET.tostring(robot))
    for link in mj.iter("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    hint = ET.Element("mujoco")
    ET.SubElement(hint, "compiler", discardvisual="true", strippath="false", balanceinertia="true")
    mj.insert(0, hint)
    return mj


def _write_mjcf(mj_urdf_path: Path, mjcf_path: Path) -> None:
    import mujoco

    spec = mujoco.MjSpec.from_file(str(mj_urdf_path))
    body = spec.body("wrist_3_link")
    if body is None:
        raise WorldError("wrist_3_link missing from the MuJoCo UR5 model")
    position, _ = tool_offset_from_wrist3()
    # quaternion (w, x, y, z) of Rx(-pi/2)
    half = np.sqrt(0.5)
    body.add_site(name=TOOL_FRAME, pos=position.tolist(), quat=[half, -half, 0.0, 0.0], size=[0.005, 0, 0])
    spec.compile()
    mjcf_path.write_text(spec.to_xml())


def _cache_dir(source: Path) -> Path:
    digest = hashlib.sha256()
    digest.update(source.read_bytes())
    digest.update(str(source).encode())
    digest.update(Path(__file__).read_bytes())  # any change to the processing below rebuilds
    digest.update(f"{TOOL_LENGTH_M}|{TOOL_RADIUS_M}|{TOOL_MASS_KG}".encode())
    return Path(tempfile.gettempdir()) / "doremi_bt_assets" / digest.hexdigest()[:16]


@cache
def ur5_assets() -> RobotAssets:
    """Build (once per process, cached on disk across processes) and return the UR5 model files."""
    root = example_robot_data_root()
    source = root / _SOURCE_URDF
    folder = _cache_dir(source)
    urdf_path = folder / "ur5_suction.urdf"
    mj_urdf_path = folder / "ur5_suction_mujoco.urdf"
    mjcf_path = folder / "ur5_suction_mujoco.xml"
    if not (urdf_path.is_file() and mjcf_path.is_file()):
        folder.mkdir(parents=True, exist_ok=True)
        robot = ET.parse(source).getroot()
        _resolve_package_paths(robot, root)
        _strip_helpers(robot)
        _stl_visuals(robot)
        _add_suction_tool(robot)
        # Write to temporary names, then rename: concurrent test processes never see half a file.
        tmp = folder / f"ur5_suction.urdf.{os.getpid()}.tmp"
        ET.ElementTree(robot).write(tmp, encoding="utf-8", xml_declaration=True)
        tmp.replace(urdf_path)
        tmp = folder / f"ur5_suction_mujoco.urdf.{os.getpid()}.tmp"
        ET.ElementTree(_mujoco_urdf(robot)).write(tmp, encoding="utf-8", xml_declaration=True)
        tmp.replace(mj_urdf_path)
        tmp_mjcf = folder / f"ur5_suction_mujoco.xml.{os.getpid()}.tmp"
        _write_mjcf(mj_urdf_path, tmp_mjcf)
        tmp_mjcf.replace(mjcf_path)
    return RobotAssets(
        urdf_path=urdf_path, mjcf_path=mjcf_path, tool_frame=TOOL_FRAME, joint_names=ARM_JOINT_NAMES
    )
