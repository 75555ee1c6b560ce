"""The URDF a user brings, read before any parser sees it: the kinematic tree, its faults in
one line, the joints to lock, ``package://`` files.

A URDF exported from a ROS package carries much more than the kinematic tree
(``<transmission>``, ``<ros2_control>``, ``<gazebo>``, ``<sensor>``, materials). Only the
``<link>`` and ``<joint>`` elements directly under ``<robot>`` (and the named
``<material>`` colours the links' visuals refer to, and MuJoCo's own ``<mujoco>``
extension) count; every other element is dropped from the text handed to Pinocchio and
MuJoCo (:func:`kinematic_xml`).

Faults caught here, each a :class:`UrdfError` naming the joint or link (Pinocchio's own
parser crashes on some of them, e.g. it segfaults on a 10 000-link chain, and prints others
to the C++ ``stderr``):

- more than :data:`MAX_URDF_BYTES` bytes or :data:`MAX_LINKS` links (the tree's depth is at
  most its number of links);
- malformed XML, a root element other than ``<robot>``;
- a link with two parents, a joint naming an unknown link, no single root link;
- a joint type other than revolute, continuous, prismatic, fixed; a revolute or prismatic
  joint's axis ``0 0 0``;
- a revolute or prismatic joint without ``<limit>`` or with ``lower >= upper`` (``lower`` and
  ``upper`` default to 0 in URDF), or a mimic joint of a joint the file does not have, that
  the camera needs; off the camera chain such a joint is locked (at 0), as a robot's
  wheels often are;
- a ``.urdf`` still holding xacro (a ``<xacro:...>`` element, a ``${...}`` expression);
- a moving joint with ``velocity="0"``: URDF requires the attribute, and 0 would mean a
  joint that cannot move; vsasfm does not read it as "no limit" (a silent change of
  meaning) but refuses it on the joints it drives, naming the joint; a joint off the camera
  chain is locked and its velocity not read.

Locking (:func:`plan_locks`): the joints that do not move the camera (fingers, other
branches: not on the path from the root to the camera frame) are locked at their neutral
value (0, clipped into the joint's range), and ``locked`` (``robot.locked_joints``) locks
more at the given values. A mimic joint off the chain is locked (at ``multiplier *
value(master) + offset``, its master's locked value or neutral); on the chain it is locked
so too when its master is locked, else refused (its velocity is not an independent
``q_dot``; lock it or its master). A locked joint
becomes a fixed joint in :func:`kinematic_xml`'s text, its value folded into the origin, so
Pinocchio and MuJoCo read the same reduced arm. A joint left at value 0 keeps its origin
text unchanged (the shipped URDFs are parsed as before, bit for bit).
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = ["MAX_LINKS", "MAX_URDF_BYTES", "LockPlan", "UrdfDescription", "UrdfError",
           "UrdfJoint", "frame_choices", "kinematic_xml", "plan_locks", "read_urdf",
           "resolve_package_uri"]

#: The largest URDF file read (bytes): the biggest arm descriptions are a few hundred kB.
MAX_URDF_BYTES = 16_000_000
#: The most links of a URDF read (a humanoid has about 100); Pinocchio's recursive parser
#: crashes the process on a chain of 10 000.
MAX_LINKS = 1000
_ACCEPTED = ("revolute", "continuous", "prismatic", "fixed")
_MOVING = ("revolute", "continuous", "prismatic")


class UrdfError(ValueError):
    """A URDF robot that cannot be built; ``arg`` names the argument at fault
    (``"urdf_path"``, ``"camera_frame"``, ``"eMc"``, ``"locked_joints"``,
    ``"acceleration_limits"``, ``"package_dirs"``) so the configuration layer can name its
    own key (``robot.urdf``, ...)."""

    def __init__(self, arg: str, message: str) -> None:
        super().__init__(f"{arg}: {message}")
        self.arg = arg


@dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` of the tree (``axis`` normalized; limits ``None`` when absent)."""

    name: str
    kind: str
    parent: str
    child: str
    axis: tuple[float, float, float]
    lower: float | None
    upper: float | None
    velocity: float | None
    mimic: tuple[str, float, float] | None  # (master joint, multiplier, offset)
    #: Why the joint cannot be driven ("" when it can): a revolute or prismatic joint without
    #: ``<limit>`` or with ``lower >= upper``. Refused when the joint would be active
    #: (:func:`plan_locks`); a joint off the camera chain is locked and its limits not used.
    fault: str = ""

    @property
    def moving(self) -> bool:
        return self.kind in _MOVING

    def neutral(self) -> float:
        """0 clipped into ``[lower, upper]`` (a continuous joint: 0)."""
        if self.kind == "continuous" or self.lower is None or self.upper is None \
                or self.lower > self.upper:
            return 0.0
        return float(min(max(0.0, self.lower), self.upper))


@dataclass
class UrdfDescription:
    """The kinematic tree of a URDF (:func:`read_urdf`)."""

    path: Path
    root: ET.Element  # the <robot> element, kinematic elements only
    name: str
    links: list[str]
    joints: dict[str, UrdfJoint]  # document order
    parent_of: dict[str, str]  # child link -> joint
    root_link: str

    def link_of(self, frame: str) -> str | None:
        """The link a frame name stands for: a link, or the child link of a joint (Pinocchio
        makes a frame of every joint)."""
        if frame in self.parent_of or frame == self.root_link:
            return frame
        j = self.joints.get(frame)
        return None if j is None else j.child

    def chain(self, link: str) -> list[str]:
        """The joints from the root link to ``link`` (root first)."""
        out = []
        while link in self.parent_of:
            j = self.parent_of[link]
            out.append(j)
            link = self.joints[j].parent
        return out[::-1]

    def frames(self) -> list[str]:
        """Links and joints, sorted (for messages)."""
        return sorted(set(self.links) | set(self.joints))


def _where(path: Path) -> str:
    return repr(str(path))


def _text(path: Path) -> str:
    """The URDF text of ``path`` (a ``.xacro`` expanded with the PyPI ``xacro`` package)."""
    if path.is_dir():
        raise UrdfError("urdf_path", f"{_where(path)} is a folder (allowed: a .urdf or "
                                     ".xacro file)")
    if not path.is_file():
        shipped = Path(__file__).resolve().parent / "urdf"
        also = ""
        if path.parent == shipped:  # robot.urdf = "package:NAME.urdf"
            names = ", ".join(f"package:{p.name}" for p in sorted(shipped.glob("*.urdf")))
            also = f" (allowed: a path, or a shipped URDF: {names})"
        raise UrdfError("urdf_path", f"no such file {_where(path)}{also}")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise UrdfError("urdf_path", f"{_where(path)} is {size} bytes (allowed: a URDF of at "
                                     f"most {MAX_URDF_BYTES} bytes)")
    if path.suffix == ".xacro":
        return _expand_xacro(path)
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfError("urdf_path", f"cannot read {_where(path)} as UTF-8 text ({exc})") \
            from None


def _expand_xacro(path: Path) -> str:
    try:
        import xacro
    except ImportError:
        raise UrdfError("urdf_path", f"{_where(path)} is a xacro file: install xacro (pip "
                                     "install xacro, in vsasfm's 'robots' extra) or expand it "
                                     f"first: xacro {path.name} > {path.stem}") from None
    try:
        doc = xacro.process_file(str(path))
        text = doc.toxml()
    except BaseException as exc:  # xacro raises its own errors and SystemExit
        if isinstance(exc, KeyboardInterrupt):
            raise
        detail = " ".join(str(exc).split())[:300]
        raise UrdfError("urdf_path", f"{_where(path)}: xacro cannot expand it ({detail}); "
                                     f"expand it in its ROS workspace: xacro {path.name} > "
                                     f"{path.stem}") from None
    if len(text) > MAX_URDF_BYTES:
        raise UrdfError("urdf_path", f"{_where(path)} expands to {len(text)} bytes (allowed: "
                                     f"at most {MAX_URDF_BYTES})")
    return text


def _floats(s: str | None, n: int, what: str, where: str) -> tuple[float, ...] | None:
    if s is None:
        return None
    try:
        v = tuple(float(x) for x in s.split())
    except ValueError:
        v = ()
    if len(v) != n or not all(math.isfinite(x) for x in v):
        raise UrdfError("urdf_path", f"{where}: {what}={s!r} (allowed: {n} finite "
                                    f"number{'s' if n > 1 else ''})")
    return v


def _limit(el: ET.Element | None, key: str, where: str) -> float | None:
    if el is None or el.get(key) is None:
        return None
    v = _floats(el.get(key), 1, f"<limit {key}>", where)
    return None if v is None else v[0]


#: The XML namespaces of xacro (both spellings found in ROS packages).
_XACRO_NS = ("{http://wiki.ros.org/xacro}", "{http://www.ros.org/wiki/xacro}")


def _refuse_xacro(root: ET.Element, path: Path, wh: str) -> None:
    """A ``.urdf`` that still holds xacro (an element ``<xacro:...>``, or a ``${...}`` /
    ``$(...)`` expression in an attribute of a link or joint) was not expanded: its macros
    would be dropped and its expressions misread, so it is refused, saying how to expand it.
    (A ``.xacro`` file is expanded before it gets here; an exported URDF often keeps the
    ``xmlns:xacro`` declaration alone, which is harmless. Read: the elements under
    ``<robot>`` and the subtrees of the links and joints, the parts vsasfm uses.)"""
    fix = (f"expand it first: xacro {path.name} > {path.stem}_expanded.urdf, or name it "
           f"{path.stem}.urdf.xacro so that vsasfm expands it")
    tree = [el for top in root if top.tag in ("link", "joint") for el in top.iter()]
    for el in [*root, *tree]:
        if isinstance(el.tag, str) and el.tag.startswith(_XACRO_NS):
            tag = "xacro:" + el.tag.split("}", 1)[1]
            raise UrdfError("urdf_path", f"{wh} holds unexpanded xacro (<{tag}>): {fix}")
    for el in tree:
        for k, v in el.attrib.items():
            if "${" in v or "$(" in v:
                raise UrdfError("urdf_path", f"{wh} holds an unexpanded xacro expression "
                                             f"(<{el.tag} {k}={v!r}>): {fix}")


def read_urdf(path: str | os.PathLike[str]) -> UrdfDescription:
    """Read and check the kinematic tree of a URDF (see the module notes); a
    :class:`UrdfError` naming ``urdf_path`` and the joint or link at fault."""
    p = Path(path)
    text = _text(p)
    wh = _where(p)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError("urdf_path", f"{wh} is not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise UrdfError("urdf_path", f"{wh}: the root element is <{root.tag}>, a URDF has "
                                     "<robot>")
    _refuse_xacro(root, p, wh)
    keep = [c for c in root if c.tag in ("link", "joint", "material", "mujoco")]
    link_els = [c for c in keep if c.tag == "link"]
    if len(link_els) > MAX_LINKS:
        raise UrdfError("urdf_path", f"{wh} has {len(link_els)} links (allowed: at most "
                                     f"{MAX_LINKS})")
    clean = ET.Element("robot", dict(root.attrib))
    clean.extend(keep)
    links = []
    for el in link_els:
        name = el.get("name")
        if not name:
            raise UrdfError("urdf_path", f"{wh}: a <link> has no name")
        if name in links:
            raise UrdfError("urdf_path", f"{wh}: link {name!r} is defined twice")
        links.append(name)
    link_set = set(links)
    joints: dict[str, UrdfJoint] = {}
    parent_of: dict[str, str] = {}
    for el in (c for c in keep if c.tag == "joint"):
        name, kind = el.get("name", ""), el.get("type", "")
        w = f"{wh}: joint {name!r}"
        if not name:
            raise UrdfError("urdf_path", f"{wh}: a <joint> has no name")
        if name in joints:
            raise UrdfError("urdf_path", f"{wh}: joint {name!r} is defined twice")
        if kind not in _ACCEPTED:
            raise UrdfError("urdf_path", f"{w} has type {kind!r}; allowed: "
                                         f"{', '.join(_ACCEPTED)} (a floating or planar joint "
                                         "is not a joint of an arm; a base fixed in the world: "
                                         'type="fixed")')
        pe, ce = el.find("parent"), el.find("child")
        parent = None if pe is None else pe.get("link")
        child = None if ce is None else ce.get("link")
        for role, ln in (("parent", parent), ("child", child)):
            if not ln or ln not in link_set:
                raise UrdfError("urdf_path", f"{w}: its {role} link {ln!r} is not a <link> of "
                                             "the file")
        assert parent is not None and child is not None
        if child in parent_of:
            raise UrdfError("urdf_path", f"{wh}: link {child!r} has two parents (joints "
                                         f"{parent_of[child]!r} and {name!r}; a URDF is a "
                                         "tree: each link has at most one parent joint)")
        parent_of[child] = name
        axis: tuple[float, ...] = (1.0, 0.0, 0.0)
        ae = el.find("axis")
        if ae is not None and ae.get("xyz") is not None:
            axis = _floats(ae.get("xyz"), 3, "<axis xyz>", w) or axis
        nrm = math.sqrt(sum(a * a for a in axis))
        if kind in _MOVING and nrm < 1e-12:
            given = "0 0 0" if ae is None else ae.get("xyz", "0 0 0")
            raise UrdfError("urdf_path", f"{w} has axis '{given}' (allowed: a nonzero "
                                         "direction, e.g. '0 0 1')")
        oe = el.find("origin")
        _floats(oe.get("xyz") if oe is not None else None, 3, "<origin xyz>", w)
        _floats(oe.get("rpy") if oe is not None else None, 3, "<origin rpy>", w)
        lim = el.find("limit")
        lower, upper = _limit(lim, "lower", w), _limit(lim, "upper", w)
        fault = ""
        if kind in ("revolute", "prismatic"):
            if lim is None:
                fault = (f"{w} ({kind}) has no <limit> (URDF requires lower, upper, velocity "
                         "and effort)")
            else:
                lower = 0.0 if lower is None else lower
                upper = 0.0 if upper is None else upper
                if not lower < upper:
                    fault = (f"{w} has limits [{lower}, {upper}] (need lower < upper; a joint "
                             "that cannot move is fixed)")
        mimic = None
        me = el.find("mimic")
        if me is not None and kind in _MOVING:
            mimic = (me.get("joint", ""),
                     (_floats(me.get("multiplier"), 1, "<mimic multiplier>", w) or (1.0,))[0],
                     (_floats(me.get("offset"), 1, "<mimic offset>", w) or (0.0,))[0])
        joints[name] = UrdfJoint(name, kind, parent, child,
                                 tuple(a / nrm for a in axis) if nrm else (1.0, 0.0, 0.0),  # type: ignore[arg-type]
                                 lower, upper, _limit(lim, "velocity", w), mimic, fault)
    if not links:
        raise UrdfError("urdf_path", f"{wh} has no <link> (allowed: a URDF describing a robot: "
                                     "<link> and <joint> elements under <robot>)")
    roots = [ln for ln in links if ln not in parent_of]
    if len(roots) != 1:
        what = "no root link (a cycle)" if not roots else f"{len(roots)} root links " \
            f"({', '.join(repr(r) for r in roots[:5])}{', ...' if len(roots) > 5 else ''})"
        raise UrdfError("urdf_path", f"{wh} has {what}; a URDF is one tree: every link but "
                                     "the root has one parent joint")
    for j in list(joints.values()):  # refused on the camera chain only (plan_locks)
        if j.mimic is not None and j.mimic[0] not in joints:
            joints[j.name] = replace(j, mimic=None, fault=f"{wh}: joint {j.name!r} mimics "
                                                          f"{j.mimic[0]!r}, which is not a "
                                                          "joint of the file")
    return UrdfDescription(p, clean, root.get("name", "robot"), links, joints, parent_of,
                           roots[0])


@dataclass(frozen=True)
class LockPlan:
    """Which joints move (``active``, in the order of the tree) and which are locked
    (``locked``: name -> value, m or rad), with why (``reasons``: name -> text)."""

    active: tuple[str, ...]
    locked: dict[str, float] = field(default_factory=dict)
    reasons: dict[str, str] = field(default_factory=dict)


#: Up to this many frames, a message lists them all.
_LIST_FRAMES = 40


def frame_choices(desc: UrdfDescription, wrong: str) -> str:
    """The frames a camera can be put on, for a message about ``wrong``: all of them for a
    small robot; for a large one (a humanoid has hundreds) the names closest to ``wrong``
    and how to list the rest."""
    names = [f for f in desc.frames() if f]
    if len(names) <= _LIST_FRAMES:
        return "frames: " + ", ".join(names)
    close = difflib.get_close_matches(wrong, names, n=5, cutoff=0.6)
    near = f"closest: {', '.join(close)}; " if close else ""
    return f"{near}{len(names)} frames, listed by vsasfm robot {desc.path.name}"


def plan_locks(desc: UrdfDescription, camera_frame: str,
               locked: Mapping[str, float] | None = None) -> LockPlan:
    """The joints to drive and to lock for a camera on ``camera_frame`` (module notes)."""
    link = desc.link_of(camera_frame)
    if link is None:
        raise UrdfError("camera_frame", f"{camera_frame!r} is not a frame of "
                                        f"{_where(desc.path)} "
                                        f"({frame_choices(desc, camera_frame)})")
    chain = set(desc.chain(link))
    given = dict(locked or {})
    for name, v in given.items():
        j = desc.joints.get(name)
        moving = [n for n, jj in desc.joints.items() if jj.moving]
        if j is None or not j.moving:
            raise UrdfError("locked_joints", f"{name!r} is not a moving joint of "
                                             f"{_where(desc.path)} (allowed: "
                                             f"{', '.join(moving)})")
        if not (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
                and math.isfinite(v)):  # numpy scalars too (a value taken from an array)
            raise UrdfError("locked_joints", f"{name}: expected a finite number, got {v!r}")
        if j.kind != "continuous" and j.lower is not None and j.upper is not None \
                and not j.lower <= v <= j.upper:
            raise UrdfError("locked_joints", f"{name} = {v} is outside its range "
                                             f"[{j.lower}, {j.upper}]")
    out: dict[str, float] = {}
    why: dict[str, str] = {}
    active = []
    for name, j in desc.joints.items():
        if not j.moving:
            continue
        if name in given:
            out[name], why[name] = float(given[name]), "robot.locked_joints"
        elif name not in chain:
            why[name] = "does not move the camera frame"
            out[name] = j.neutral()
        elif j.mimic is not None and (j.mimic[0] in given or j.mimic[0] not in chain):
            out[name] = 0.0  # its master is locked: it is too, at its mimic value (below)
        elif j.mimic is not None:
            raise UrdfError("urdf_path", f"{_where(desc.path)}: joint {name!r} mimics "
                                         f"{j.mimic[0]!r} on the chain to {camera_frame!r} "
                                         "(its velocity is not an independent joint velocity; "
                                         f"lock it or {j.mimic[0]!r} with robot.locked_joints)")
        elif j.fault:
            raise UrdfError("urdf_path", f"{j.fault}; it is on the chain to {camera_frame!r} "
                                         "(allowed: its real limits, or lock it with "
                                         "robot.locked_joints)")
        else:
            active.append(name)
    for name in list(out):  # a locked mimic follows its master's locked (or neutral) value
        j = desc.joints[name]
        if j.mimic is not None and name not in given:
            master, mult, off = j.mimic
            mv = out.get(master, desc.joints[master].neutral())
            v = mult * mv + off
            if j.kind != "continuous" and j.lower is not None and j.upper is not None \
                    and j.lower <= j.upper:
                v = min(max(v, j.lower), j.upper)
            out[name] = v
            why[name] = f"mimics {master!r}, locked"
    if not any(j.moving for j in desc.joints.values()):
        raise UrdfError("urdf_path", f"{_where(desc.path)}: the robot has no movable joint")
    if not active:
        raise UrdfError("camera_frame", f"no moving joint between the root "
                                        f"{desc.root_link!r} and {camera_frame!r} is left "
                                        "unlocked (the camera would not move)")
    return LockPlan(tuple(active), out, why)


def _rot(axis: Iterable[float], angle: float) -> np.ndarray:
    a = np.asarray(list(axis), dtype=np.float64)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    return _rot((0, 0, 1), y) @ _rot((0, 1, 0), p) @ _rot((1, 0, 0), r)


def _matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    p = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(p)) < 1e-12:  # gimbal lock: yaw absorbed into roll
        return math.atan2(-R[1, 2], R[1, 1]), p, 0.0
    return math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0])


def kinematic_xml(desc: UrdfDescription, locked: Mapping[str, float] | None = None) -> str:
    """The URDF text of the kinematic elements only, with the ``locked`` joints made fixed at
    their values (the value folded into the joint's origin; the origin text is kept when
    the value is 0)."""
    root = desc.root
    if locked:
        root = ET.fromstring(ET.tostring(root))  # a copy: desc stays as read
        for el in root.findall("joint"):
            name = el.get("name", "")
            if name not in locked:
                continue
            j = desc.joints[name]
            v = float(locked[name])
            for tag in ("mimic", "limit", "dynamics", "safety_controller", "calibration"):
                for sub in el.findall(tag):
                    el.remove(sub)
            el.set("type", "fixed")
            if v == 0.0:
                continue
            org = el.find("origin")
            if org is None:
                org = ET.SubElement(el, "origin")
            xyz = np.array(_floats(org.get("xyz"), 3, "", "") or (0.0, 0.0, 0.0))
            R = _rpy_matrix(*(_floats(org.get("rpy"), 3, "", "") or (0.0, 0.0, 0.0)))
            if j.kind == "prismatic":
                xyz = xyz + R @ (np.array(j.axis) * v)
            else:
                R = R @ _rot(j.axis, v)
            org.set("xyz", " ".join(repr(float(x)) for x in xyz))
            org.set("rpy", " ".join(repr(float(x)) for x in _matrix_rpy(R)))
    return ET.tostring(root, encoding="unicode")


def resolve_package_uri(uri: str, urdf_path: str | os.PathLike[str],
                        package_dirs: Iterable[str | os.PathLike[str]] = ()) -> Path | None:
    """The file a mesh ``filename`` names, ``None`` when it is not found.

    ``package://PKG/REST`` is looked up, in this order, in each of ``package_dirs``
    (``D/PKG/REST``, or ``D/REST`` when ``D`` is itself the folder ``PKG``), the folders of
    ``ROS_PACKAGE_PATH`` (the same two forms), the ``share`` folders of
    ``AMENT_PREFIX_PATH`` (``P/share/PKG/REST``), then the folders above the URDF (one of
    them named ``PKG``, or holding ``PKG``). ``file://PATH`` is ``PATH``; a relative path is
    the URDF folder's.
    """
    base = Path(urdf_path).resolve().parent
    if uri.startswith("file://"):
        p = Path(uri[len("file://"):])
        return p if p.is_file() else None
    if not uri.startswith("package://"):
        p = Path(uri)
        p = p if p.is_absolute() else base / p
        return p if p.is_file() else None
    pkg, _, rest = uri[len("package://"):].partition("/")
    cands: list[Path] = []
    env = os.environ
    dirs = [Path(d) for d in package_dirs]
    dirs += [Path(d) for d in env.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    for d in dirs:
        cands += [d / pkg / rest, d / rest] if d.name == pkg else [d / pkg / rest]
    cands += [Path(d) / "share" / pkg / rest
              for d in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if d]
    for d in (base, *base.parents):
        cands += [d / rest] if d.name == pkg else [d / pkg / rest]
    for c in cands:
        if c.is_file():
            return c
    return None
