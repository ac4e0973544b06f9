"""Robots from URDF: the base-to-tip chain of a URDF tree, read with yourdfpy (meshes are never loaded).

Input hardening is ours, because yourdfpy does none (on broken XML its ``URDF.load`` even falls back
to a *recovering* parse): documents larger than a size cap are refused before parsing; the XML is
parsed strictly with lxml (no DTD loaded, no entity expanded or fetched, no network, no XInclude,
broken XML not repaired); entity declarations and external DTDs are refused outright (a URDF needs
none), so "billion laughs" and file-inclusion attacks fail fast. On that tree, only names and
``<parent>``/``<child>`` links are read, to check that the links form a tree and to find the
base-to-tip path (see :func:`_structure` for why this comes before yourdfpy).

Everything else the chain needs comes from yourdfpy's public model (``URDF.joint_map``: type, origin,
axis, limit, mimic), which reads the tree written out again (without DOCTYPE, comments or processing
instructions), without scene graph and without meshes, so missing mesh files and ``package://`` URIs
do not matter. The values of the joints on the path are then checked (finite origin, axis and limits,
a limit where one is required, no floating or planar joint); yourdfpy reads every element, so a
value it cannot read anywhere is an error, but values it can read off the path are not checked. Where
yourdfpy would silently read wrong numbers, a small check of the raw text of the path's joints remains
(:func:`_check_chain_text`).

Every problem is reported as :class:`~robustik.errors.URDFError` naming the source and the reason, or as
:class:`~robustik.errors.UnknownLinkError` / :class:`~robustik.errors.ModelError` for a ``base`` or
``tip`` that does not fit the document.
"""

from __future__ import annotations

import difflib
import io
import math
import os
import stat
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robustik.errors import InvalidParameter, ModelError, UnknownLinkError, URDFError

if TYPE_CHECKING:
    from robustik.model.robot import Joint, JointType, Mimic, Robot

__all__ = ["MAX_URDF_BYTES", "robot_from_urdf"]

# Real robot descriptions are a few hundred kB (meshes live in other files); a larger document is
# refused before parsing so that hostile input cannot stall the caller.
MAX_URDF_BYTES = 8 * 1024 * 1024

_CHAIN_TYPES = ("revolute", "continuous", "prismatic", "fixed")
_URDF_TYPES = (*_CHAIN_TYPES, "floating", "planar")
_XACRO_NS = "http://www.ros.org/wiki/xacro"
# How many names a message lists before it says "... and N more".
_LISTED = 40
# Suggest close matches of a mistyped link name only for documents of a sane size (difflib is slow).
_SUGGEST_UP_TO = 5000


def _short(text: str, limit: int = 80) -> str:
    """``text`` quoted, cut to ``limit`` characters so that hostile values cannot flood a message."""
    if len(text) <= limit:
        return repr(text)
    return repr(text[:limit]) + f"... ({len(text)} characters)"


def _names(names: list[str]) -> str:
    """A list of names for a message, cut after ``_LISTED`` entries."""
    shown = ", ".join(_short(x, 60) for x in names[:_LISTED])
    if len(names) > _LISTED:
        shown += f", ... and {len(names) - _LISTED} more"
    return f"[{shown}]"


# --- reading and hardening ------------------------------------------------------------------------


def _read(
    source: str | bytes | os.PathLike[str],
    max_bytes: int,
    error: Callable[[str, str], ModelError] = URDFError,
    kind: str = "URDF",
) -> tuple[bytes, str]:
    """The document's bytes and a label for messages (the path, or ``"<string>"``).

    ``error(label, reason)`` builds the exception (MJCF documents are read by the same rules), and
    ``kind`` names the format in messages.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        if len(data) > max_bytes:
            raise error("<bytes>", f"document of {len(data)} bytes exceeds the limit of {max_bytes} bytes")
        return data, "<bytes>"
    if isinstance(source, str) and not source.strip("\ufeff \t\r\n"):
        raise error("<string>", "the document is empty (got an empty string, not XML text or a path)")
    if isinstance(source, str) and source.lstrip("\ufeff \t\r\n").startswith("<"):
        # Every character is at least one byte in UTF-8: refuse a huge text before encoding it.
        if len(source) > max_bytes:
            raise error("<string>", f"text of {len(source)} characters exceeds the limit of {max_bytes}")
        # lxml refuses white space before an XML declaration; it cannot matter in given text.
        data = source.lstrip("\ufeff \t\r\n").encode("utf-8", errors="surrogatepass")
        if len(data) > max_bytes:
            raise error("<string>", f"text of {len(data)} bytes exceeds the limit of {max_bytes} bytes")
        return data, "<string>"
    if not isinstance(source, (str, os.PathLike)):
        raise error(
            f"<{type(source).__name__}>",
            f"expected a file path or the {kind} text (a string starting with '<'), "
            f"got {type(source).__name__}",
        )
    try:
        path = Path(source)
    except TypeError as exc:
        raise error(f"<{type(source).__name__}>", f"not a usable path: {exc}") from None
    label = str(path)
    if not label.isprintable():
        label = repr(label)[1:-1]
    if len(label) > 200:
        label = label[:200] + "..."
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(label, "no such file") from None
    except (OSError, ValueError) as exc:  # a name too long, a NUL byte, no permission, ...
        raise error(label, f"cannot open the file: {getattr(exc, 'strerror', None) or exc}") from None
    if stat.S_ISDIR(info.st_mode):
        raise error(label, f"is a directory, not a {kind} file")
    if not stat.S_ISREG(info.st_mode):
        raise error(label, "is not a regular file (a device, socket or pipe?)")
    if info.st_size > max_bytes:
        raise error(label, f"file of {info.st_size} bytes exceeds the limit of {max_bytes} bytes")
    try:
        with path.open("rb") as handle:
            data = handle.read(max_bytes + 1)  # the file may have grown since stat()
    except OSError as exc:
        raise error(label, f"cannot read the file: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise error(label, f"file exceeds the limit of {max_bytes} bytes")
    return data, label


def _has_entity_declaration(data: bytes) -> bool:
    # Dropping NUL bytes makes the test hold for UTF-16 and UTF-32 text too, with or without a BOM.
    return b"<!ENTITY" in data or (b"\x00" in data and b"<!ENTITY" in data.replace(b"\x00", b""))


def _parse_xml(data: bytes, label: str) -> Any:
    """The ``<robot>`` element of a well-formed, entity-free document, parsed strictly."""
    try:
        from lxml import etree
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise ModelError("URDF loading needs lxml: pip install 'robustik[urdf]'") from None

    if not data.strip():
        raise URDFError(label, "the document is empty")
    if _has_entity_declaration(data):
        raise URDFError(
            label,
            "the document declares XML entities (<!ENTITY ...>); they are refused because they can "
            "expand without bound or include other files, and a URDF needs none",
        )
    parser = etree.XMLParser(
        resolve_entities=False,
        no_network=True,
        load_dtd=False,
        dtd_validation=False,
        huge_tree=False,
        remove_comments=True,
        remove_pis=True,
        recover=False,
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise URDFError(label, f"not well-formed XML: {exc.msg}") from None
    except (etree.LxmlError, ValueError) as exc:  # e.g. an encoding declaration lxml refuses
        raise URDFError(label, f"unreadable XML: {exc}") from None
    if root is None:
        raise URDFError(label, "the document is empty")
    docinfo = root.getroottree().docinfo
    dtd = docinfo.internalDTD
    if dtd is not None and any(True for _ in dtd.iterentities()):  # an encoding the scan missed
        raise URDFError(label, "the document declares XML entities; they are refused, and a URDF needs none")
    if docinfo.system_url or docinfo.public_id:
        raise URDFError(
            label, "the document refers to an external DTD; it is refused (a URDF needs no DOCTYPE)"
        )
    if not isinstance(root.tag, str) or etree.QName(root).localname != "robot":
        tag = root.tag if isinstance(root.tag, str) else "?"
        raise URDFError(label, f"the root element must be <robot>, got <{_short(tag, 60)[1:-1]}>")
    for el in root.iterchildren("{" + _XACRO_NS + "}*"):
        raise URDFError(
            label,
            f"the document holds unexpanded xacro (<xacro:{etree.QName(el).localname}>); "
            "run it through xacro first: xacro robot.urdf.xacro > robot.urdf",
        )
    # yourdfpy reads un-namespaced tags only: a <robot xmlns="..."> (rare) has its namespace dropped.
    namespace = etree.QName(root).namespace
    if namespace is not None:
        for el in root.iter("{" + namespace + "}*"):
            el.tag = etree.QName(el).localname
        etree.cleanup_namespaces(root)
    return root


def _structure(root: Any, label: str) -> tuple[list[str], dict[str, tuple[str, str]], dict[str, Any]]:
    """Link names in document order, the joint above each child link, and the ``<joint>`` elements.

    Only names and ``<parent>``/``<child>`` links are read, before yourdfpy, for two reasons. yourdfpy
    fails with a bare ``KeyError`` or ``AttributeError`` (naming nothing) on a missing name,
    ``<parent>`` or ``<child>``, and silently reads the first of two ``<parent>`` elements. And its
    parse takes about 20 microseconds a joint (0.4 s for 20,000 joints, 1.7 s for a document at the
    size cap), several times this check: a document that is not a tree, or a base or tip that does
    not fit it, is refused without paying for it.

    Returns:
        ``(link_names, above, elements)``: ``above`` maps a child link to ``(joint name, parent link)``,
        ``elements`` a joint name to its lxml element.
    """
    link_names: list[str] = []
    for el in root.iterfind("link"):
        name = el.get("name")
        if not name:
            raise URDFError(label, f"a <link> (line {el.sourceline}) has no name")
        link_names.append(name)
    if not link_names:
        raise URDFError(label, "the document declares no <link>")
    counts = Counter(link_names)
    if len(counts) != len(link_names):
        dup = sorted(k for k, c in counts.items() if c > 1)
        raise URDFError(label, f"duplicate link names: {_names(dup)}")

    known = set(link_names)
    above: dict[str, tuple[str, str]] = {}  # child link -> (joint, parent link)
    elements: dict[str, Any] = {}
    duplicates: list[str] = []
    for el in root.iterfind("joint"):
        name = el.get("name")
        if not name:
            raise URDFError(label, f"a <joint> (line {el.sourceline}) has no name")
        where = f"joint {_short(name)}"
        ends: list[str] = []
        for role in ("parent", "child"):
            links = [sub.get("link") for sub in el.iterchildren(role)]
            if len(links) > 1:
                raise URDFError(label, f"{where}: {len(links)} <{role}> elements, expected one")
            link = links[0] if links else None
            if not link:
                raise URDFError(label, f'{where}: missing <{role} link="..."/>')
            if link not in known:
                raise URDFError(label, f"{where}: {role} link {_short(link)} is not declared as a <link>")
            ends.append(link)
        parent, child = ends
        if parent == child:
            raise URDFError(label, f"{where} connects link {_short(child)} to itself")
        if child in above:
            raise URDFError(
                label,
                f"link {_short(child)} is the child of two joints ({_short(above[child][0])} "
                f"and {_short(name)}); a URDF must be a tree",
            )
        if name in elements:
            duplicates.append(name)
        above[child] = (name, parent)
        elements[name] = el
    if duplicates:
        raise URDFError(label, f"duplicate joint names: {_names(sorted(set(duplicates)))}")

    # Walk up from every link; each link is visited once, so this is linear in the document.
    done: set[str] = set()
    for start in link_names:
        trail: list[str] = []
        on_trail: set[str] = set()
        cur = start
        while cur in above and cur not in done:
            if cur in on_trail:
                cycle = [*trail[trail.index(cur) :], cur]
                shown = " -> ".join(_short(x, 60) for x in cycle[:_LISTED])
                more = f" -> ... ({len(cycle) - _LISTED} more)" if len(cycle) > _LISTED else ""
                raise URDFError(label, f"the joints form a cycle, so the links are not a tree: {shown}{more}")
            on_trail.add(cur)
            trail.append(cur)
            cur = above[cur][1]
        done.update(trail)
        done.add(cur)
    return link_names, above, elements


def _check_origin_text(el: Any, label: str) -> None:
    """Check that the ``<origin>`` of the ``<joint>`` element ``el`` has 3 numbers in xyz and in rpy.

    yourdfpy keeps the first three numbers without a word, and with fewer it fails naming no joint.
    """
    origin = el.find("origin")
    for attribute in ("xyz", "rpy"):
        text = None if origin is None else origin.get(attribute)
        if text is not None and len(text.split()) != 3:
            raise URDFError(
                label,
                f"joint {_short(el.get('name'))}: <origin {attribute}> must be 3 numbers separated by "
                f"spaces, got {len(text.split())}: {_short(text)}",
            )


def _check_chain_text(el: Any, label: str) -> None:
    """Check the raw text of a chain joint where yourdfpy's values would hide a problem."""
    tags = [sub.tag for sub in el]
    for tag in ("origin", "axis", "limit"):
        found = tags.count(tag)
        if found > 1:  # yourdfpy reads the first
            raise URDFError(label, f"joint {_short(el.get('name'))}: {found} <{tag}> elements, expected one")
    _check_origin_text(el, label)


# --- yourdfpy's model -----------------------------------------------------------------------------


def _interpret(root: Any, label: str) -> Any:
    """The checked tree as read by yourdfpy (a ``yourdfpy.URDF``), without scene graph or meshes."""
    try:
        import yourdfpy
        from lxml import etree
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise ModelError("URDF loading needs yourdfpy: pip install 'robustik[urdf]'") from None

    # Well-formed by now, so yourdfpy's strict parse succeeds and its recovering fallback (which
    # also logs) is never used; no scene graph means no mesh, no file name handler and no log line.
    if root.get("name") is None:
        root.set("name", "")  # yourdfpy needs the attribute; a chain does without a name
    data = etree.tostring(root)
    try:
        with np.errstate(all="ignore"):  # inf angles; non-finite values are refused on the chain
            urdf = yourdfpy.URDF.load(
                io.BytesIO(data),
                build_scene_graph=False,
                build_collision_scene_graph=False,
                load_meshes=False,
                load_collision_meshes=False,
            )
    except Exception as exc:  # yourdfpy reports a bad value with whatever Python raised
        for el in root.iterfind("joint"):
            _check_origin_text(el, label)  # the usual cause, with the joint named
        detail = str(exc) if len(str(exc)) <= 200 else str(exc)[:200] + "..."
        reason = f"yourdfpy cannot read the document ({type(exc).__name__}: {detail})"
        raise URDFError(label, reason) from None
    for j in urdf.robot.joints:
        if j.type not in _URDF_TYPES:
            given = "has no type" if j.type is None else f"has an unknown type {_short(j.type)}"
            types = list(_URDF_TYPES)
            raise URDFError(label, f"joint {_short(j.name)} {given}; URDF joint types are {types}")
    return urdf


def _chain_joint(j: Any, label: str, known: set[str]) -> dict[str, Any]:
    """Origin, axis, limits, speed and mimic of a joint on the chain, from yourdfpy's values, checked.

    ``known`` holds the document's joint names: a mimic of another name is dropped with a warning.
    """
    where = f"joint {_short(j.name)}"
    if j.type not in _CHAIN_TYPES:
        raise URDFError(
            label,
            f"{where} (from {_short(j.parent)} to {_short(j.child)}) is {j.type}; only revolute, continuous, "
            "prismatic and fixed joints can be part of a serial chain (choose a base and tip that avoid it)",
        )
    origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=float)  # URDF default
    if not np.isfinite(origin).all():
        raise URDFError(label, f"{where}: the <origin> is not finite (NaN, infinity or out of range)")
    if j.type == "fixed":
        return {"origin": origin}
    axis = np.asarray(j.axis, dtype=float)  # yourdfpy gives the URDF default, x, when absent
    if axis.shape != (3,):
        raise URDFError(label, f"{where}: <axis xyz> must be 3 numbers separated by spaces, got {axis.size}")
    norm = float(np.linalg.norm(axis))
    if not math.isfinite(norm):
        raise URDFError(label, f"{where}: the axis {axis.tolist()} is not finite")
    if not norm > 1e-9:
        raise URDFError(label, f"{where}: the axis {axis.tolist()} has zero length")
    limit = j.limit
    lower, upper, speed = -math.inf, math.inf, math.inf
    if j.type in ("revolute", "prismatic"):
        if limit is None:
            hint = " (or make it continuous)" if j.type == "revolute" else ""
            raise URDFError(
                label,
                f'{where}: a {j.type} joint needs <limit lower="..." upper="..." velocity="..."/>{hint}',
            )
        # The URDF specification makes lower and upper optional, defaulting to 0.
        lower = 0.0 if limit.lower is None else float(limit.lower)
        upper = 0.0 if limit.upper is None else float(limit.upper)
        for side, value in (("lower", lower), ("upper", upper)):
            if not math.isfinite(value):
                raise URDFError(label, f"{where}: <limit> {side} is {value}, not a finite number")
        if lower > upper:
            raise URDFError(label, f"{where}: lower limit {lower} is greater than upper limit {upper}")
    if limit is not None and limit.velocity is not None:
        velocity = float(limit.velocity)
        if not math.isfinite(velocity):
            raise URDFError(label, f"{where}: <limit> velocity is {velocity}, not a finite number")
        if velocity < 0.0:
            raise URDFError(label, f"{where}: the velocity limit must be >= 0, got {velocity}")
        speed = math.inf if velocity == 0.0 else velocity  # 0 is commonly written for "unspecified"
    values = {"origin": origin, "axis": axis / norm, "lower": lower, "upper": upper, "max_speed": speed}
    if j.mimic is not None and j.mimic.joint not in known:
        # As ROS tools do (example-robot-data's Psyonic hands name "index_q1" for "Left_index_q1").
        warnings.warn(
            f"{label}: {where} mimics {_short(j.mimic.joint or '')}, which is not a joint of the URDF; "
            "it moves as a joint of its own",
            stacklevel=4,
        )
    elif j.mimic is not None:
        values["mimic"] = _mimic(j, label)
    return values


def _mimic(j: Any, label: str) -> Mimic:
    """The ``<mimic>`` of joint ``j``, checked: a named master, finite multiplier and offset."""
    from robustik.model.robot import Mimic

    where = f"joint {_short(j.name)}"
    if not j.mimic.joint:
        raise URDFError(label, f'{where}: <mimic> needs joint="..." (the master joint)')
    values = []
    for what, value, default in (("multiplier", j.mimic.multiplier, 1.0), ("offset", j.mimic.offset, 0.0)):
        value = default if value is None else float(value)
        if not math.isfinite(value):
            raise URDFError(label, f"{where}: <mimic> {what} is {value}, not a finite number")
        values.append(value)
    return Mimic(j.mimic.joint, *values)


def _masters(urdf: Any, path: list[str], label: str) -> list[Joint]:
    """The joints off the path that a mimic joint of the path follows (directly or through others)."""
    from robustik.model.robot import Joint

    on_path = set(path)
    mimics = [urdf.joint_map[name].mimic for name in path if urdf.joint_map[name].type != "fixed"]
    wanted = [m.joint for m in mimics if m is not None and m.joint in urdf.joint_map]
    masters: dict[str, Joint] = {}
    while wanted:
        name = wanted.pop()
        if name in on_path or name in masters:
            continue
        j = urdf.joint_map[name]  # _chain_joint dropped the mimics of unknown joints
        if j.type == "fixed" or j.type not in _CHAIN_TYPES:
            raise URDFError(label, f"a joint of the chain mimics joint {_short(name)}, which is {j.type}")
        values = _chain_joint(j, label, set(urdf.joint_map))
        try:
            masters[name] = Joint(name=name, type=j.type, **values)
        except (ModelError, InvalidParameter) as exc:
            raise URDFError(label, str(exc)) from None
        mimic = masters[name].mimic
        if mimic is not None:
            wanted.append(mimic.joint)
    return list(masters.values())


# --- the constructor ------------------------------------------------------------------------------


def robot_from_urdf(
    source: str | bytes | os.PathLike[str],
    base: str | None = None,
    tip: str | None = None,
    *,
    max_bytes: int = MAX_URDF_BYTES,
) -> Robot:
    """A serial chain from a URDF document.

    Args:
        source: A file path, or the XML text itself (a string starting with ``<``, or bytes).
        base: The chain's base link; defaults to the root link of the tree.
        tip: The chain's tip link; defaults to the single leaf below ``base`` (when the tree
            branches, the error lists the candidate leaves).
        max_bytes: Larger documents are refused before parsing.

    Fixed joints are folded into their neighbours; joints off the base-to-tip path are ignored (yourdfpy
    reads them, and a value it cannot read is an error, but their values are not checked). Mesh files
    and ``package://`` URIs are never opened. A ``velocity`` limit becomes the joint's ``max_speed``
    (``inf`` when absent or 0); continuous joints get limits of -inf and +inf; as the URDF
    specification says, a revolute or prismatic ``<limit>`` without ``lower`` or ``upper`` means 0.
    A ``<mimic>`` joint on the chain follows its master (see :class:`~robustik.model.Robot`); a master
    off the chain becomes one of the chain's variables, with its own limits and speed.

    Raises:
        URDFError: an unreadable, malformed or inconsistent document, or a joint on the chain that a
            serial chain cannot hold (floating, planar, or a mimic of a missing or fixed joint); the
            message names the source.
        UnknownLinkError: ``base`` or ``tip`` is not a link of the document (the message lists them).
        ModelError: ``base`` is not an ancestor of ``tip``, the tip is ambiguous, or there is no
            moving joint between them.
        InvalidParameter: ``max_bytes`` is not positive.
    """
    from robustik.model.robot import Joint, Robot

    if not isinstance(max_bytes, int) or max_bytes <= 0:
        raise InvalidParameter(f"max_bytes must be a positive integer, got {max_bytes!r}")
    data, label = _read(source, max_bytes)
    root = _parse_xml(data, label)
    link_names, above, elements = _structure(root, label)
    known = set(link_names)

    def unknown(which: str, value: object) -> UnknownLinkError:
        text = value if isinstance(value, str) else repr(value)
        hint = ""
        if isinstance(value, str) and len(link_names) <= _SUGGEST_UP_TO:
            close = difflib.get_close_matches(value, link_names, n=3)
            hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
        return UnknownLinkError(
            f"{label}: {which} link {_short(text)} is not in the URDF{hint}; "
            f"its {len(link_names)} links are: {_names(link_names)}"
        )

    roots = [x for x in link_names if x not in above]
    if base is None:
        if len(roots) > 1:
            raise URDFError(
                label,
                f"the links form {len(roots)} separate trees with roots {_names(roots)}; "
                "choose one with base=",
            )
        base = roots[0]
    elif not isinstance(base, str) or base not in known:
        raise unknown("base", base)
    if tip is None:
        children: dict[str, list[str]] = {}
        for child, (_, parent) in above.items():
            children.setdefault(parent, []).append(child)
        leaves, stack = [], [base]
        while stack:
            cur = stack.pop()
            below = children.get(cur, [])
            if not below and cur != base:
                leaves.append(cur)
            stack.extend(below)
        if not leaves:
            raise ModelError(f"{label}: no joint hangs below the base link {base!r}, so there is no chain")
        if len(leaves) > 1:
            leaves.sort()
            raise ModelError(
                f"{label}: the tree branches below {base!r} into {len(leaves)} leaves; "
                f"choose tip= among {_names(leaves)}"
            )
        tip = leaves[0]
    elif not isinstance(tip, str) or tip not in known:
        raise unknown("tip", tip)
    if base == tip:
        raise ModelError(f"{label}: base and tip are the same link {base!r}; there is no chain between them")

    path: list[str] = []  # joint names, base to tip
    cur = tip
    while cur != base:
        if cur not in above:
            reverse = base
            while reverse in above and reverse != tip:
                reverse = above[reverse][1]
            hint = "; it is the other way round: swap base and tip" if reverse == tip else ""
            raise ModelError(f"{label}: base link {base!r} is not an ancestor of tip link {tip!r}{hint}")
        path.append(above[cur][0])
        cur = above[cur][1]
    path.reverse()

    urdf = _interpret(root, label)
    known_joints = set(urdf.joint_map)
    joints: list[Joint] = []
    pending = np.eye(4)  # fixed transforms since the last moving joint
    anchors: list[tuple[int, np.ndarray]] = [(0, np.eye(4))]  # each chain link's place on the chain
    for name in path:
        _check_chain_text(elements[name], label)
        j = urdf.joint_map[name]
        values = _chain_joint(j, label, known_joints)
        if j.type == "fixed":
            pending = pending @ values["origin"]
            anchors.append((len(joints), pending.copy()))
            continue
        values["origin"] = pending @ values["origin"]
        jtype: JointType = j.type
        try:
            joints.append(Joint(name=name, type=jtype, **values))
        except (ModelError, InvalidParameter) as exc:
            raise URDFError(label, str(exc)) from None
        pending = np.eye(4)
        anchors.append((len(joints), np.eye(4)))
    if not joints:
        raise ModelError(f"{label}: only fixed joints between {base!r} and {tip!r}; the chain cannot move")
    chain_links = [base, *[urdf.joint_map[name].child for name in path]]
    masters = _masters(urdf, path, label)
    try:
        name = urdf.robot.name or "urdf_robot"
        return Robot(joints, pending, name=name, links=chain_links, masters=masters, link_anchors=anchors)
    except ModelError as exc:  # a cycle of mimic joints
        raise URDFError(label, str(exc)) from None
