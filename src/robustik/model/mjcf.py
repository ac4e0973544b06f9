"""Robots from MJCF (MuJoCo's XML): the base-to-tip chain of a model compiled by MuJoCo itself.

The document goes through the ``mujoco`` package's own parser and compiler (the ``mjcf`` extra), so
``default`` classes, ``childclass``, the compiler's angle unit and Euler sequence, ``frame`` elements,
``ref`` and ``autolimits`` mean what they mean to MuJoCo. The chain is read from the compiled
``MjModel``: each body's placement in its parent (``body_pos``, ``body_quat``), its joints in order
(``jnt_type``, ``jnt_pos``, ``jnt_axis``, ``jnt_range``, ``jnt_limited``, ``qpos0``), and a site as the
tip when one is named. A hinge joint turns its body about ``axis`` through ``pos`` by ``q - ref``, a
slide joint moves it along ``axis`` by ``q - ref``, so that ``q`` is MuJoCo's ``qpos``; the chain's
pose is then MuJoCo's ``xpos``/``xmat`` (or ``site_xpos``/``site_xmat``) of the tip relative to the base
body. A limited hinge keeps its range, an unlimited one is continuous; a slide needs a range. Ball and
free joints cannot be part of a serial chain and are refused; joints off the chain are ignored.
MJCF states no speed limits, so ``max_speed`` is unknown (``inf``).

Input hardening follows :mod:`robustik.model.urdf`: a size cap before parsing, entity declarations
and DTDs refused, and ``<include>`` only from a file source, each included file a regular file within
the cap. Mesh, height-field and texture files are not needed for kinematics: when MuJoCo cannot open
one, the model is compiled again without them (see :func:`_compile`). Every problem is reported as
:class:`~robustik.errors.MJCFError` naming the source (with MuJoCo's message where MuJoCo refused the
document), or as :class:`~robustik.errors.UnknownLinkError` / :class:`~robustik.errors.ModelError` for a
``base`` or ``tip`` that does not fit the model.
"""

from __future__ import annotations

import difflib
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robustik.errors import InvalidParameter, MJCFError, ModelError, UnknownLinkError
from robustik.model.urdf import _has_entity_declaration, _names, _read, _short
from robustik.spatial import FloatArray

if TYPE_CHECKING:
    from robustik.model.robot import Robot

__all__ = ["MAX_MJCF_BYTES", "import_mujoco", "robot_from_mjcf"]

MAX_MJCF_BYTES = 8 * 1024 * 1024
"""Larger documents (and included files) are refused before MuJoCo parses them."""

_MAX_INCLUDES = 200
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_KINDS = {_FREE: "free", _BALL: "ball", _SLIDE: "slide", _HINGE: "hinge"}


def import_mujoco() -> Any:
    """The ``mujoco`` module, or a :class:`~robustik.errors.ModelError` that names the extra to install."""
    try:
        import mujoco
    except ImportError:
        raise ModelError(
            "MJCF models and the physics slave need MuJoCo: pip install 'robustik[mjcf]'"
        ) from None
    return mujoco


def _check_includes(data: bytes, path: Path | None, label: str, max_bytes: int) -> None:
    """Refuse entities, DTDs and ``<include>`` elements that are not regular files within the cap."""
    from lxml import etree

    if _has_entity_declaration(data):
        raise MJCFError(label, "the document declares XML entities (<!ENTITY ...>); they are refused")
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False, recover=False
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise MJCFError(label, f"not well-formed XML: {exc.msg}") from None
    except (etree.LxmlError, ValueError) as exc:
        raise MJCFError(label, f"unreadable XML: {exc}") from None
    docinfo = root.getroottree().docinfo
    if docinfo.internalDTD is not None or docinfo.system_url or docinfo.public_id:
        raise MJCFError(label, "the document has a DOCTYPE; it is refused (MJCF needs none)")
    if not isinstance(root.tag, str) or root.tag != "mujoco":
        tag = root.tag if isinstance(root.tag, str) else "?"
        raise MJCFError(label, f"the root element must be <mujoco>, got <{_short(tag, 60)[1:-1]}>")
    pending = [(root, path)]
    seen = 0
    while pending:
        element, where = pending.pop()
        for include in element.iter("include"):
            name = include.get("file")
            if where is None:
                raise MJCFError(label, "<include> needs a file source (the path of the model), not XML text")
            if not name:
                raise MJCFError(label, f'<include> (line {include.sourceline}) needs file="..."')
            seen += 1
            if seen > _MAX_INCLUDES:
                raise MJCFError(label, f"more than {_MAX_INCLUDES} <include> elements")
            target = where.parent / name
            included, _ = _read(target, max_bytes, MJCFError, "MJCF")
            if _has_entity_declaration(included):
                raise MJCFError(str(target), "the included file declares XML entities; they are refused")
            try:
                pending.append((etree.fromstring(included, parser), target))
            except (etree.LxmlError, ValueError) as exc:
                raise MJCFError(str(target), f"the included file is not well-formed XML: {exc}") from None


def _compile(mujoco: Any, data: bytes, path: Path | None, label: str) -> Any:
    """The compiled ``MjModel``; without mesh, height-field and texture files if MuJoCo misses one."""
    try:
        if path is not None:
            return mujoco.MjModel.from_xml_path(str(path))
        return mujoco.MjModel.from_xml_string(data.decode("utf-8", errors="replace"))
    except ValueError as exc:
        message = str(exc).strip()
        if "Error opening file" not in message and "resource not found" not in message:
            raise MJCFError(label, f"MuJoCo cannot compile the model: {message}") from None
    # A missing asset file: the kinematics do not need it. Drop the assets and what uses them; bound
    # the masses and inertias that mesh geoms would have given (they do not enter the chain).
    try:
        if path is not None:
            spec = mujoco.MjSpec.from_file(str(path))
        else:
            spec = mujoco.MjSpec.from_string(data.decode("utf-8", errors="replace"))
        for geom in list(spec.geoms):
            if geom.type in (
                mujoco.mjtGeom.mjGEOM_MESH,
                mujoco.mjtGeom.mjGEOM_HFIELD,
                mujoco.mjtGeom.mjGEOM_SDF,
            ):
                spec.delete(geom)
        for asset in (*spec.meshes, *spec.hfields, *spec.skins, *spec.materials, *spec.textures):
            spec.delete(asset)
        spec.compiler.boundmass = max(spec.compiler.boundmass, 1e-6)
        spec.compiler.boundinertia = max(spec.compiler.boundinertia, 1e-12)
        return spec.compile()
    except ValueError as exc:
        raise MJCFError(label, f"MuJoCo cannot compile the model: {str(exc).strip()}") from None


def _quat_matrix(mujoco: Any, pos: FloatArray, quat: FloatArray) -> FloatArray:
    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = pos
    return T


def _translation(p: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _axis_angle(axis: FloatArray, angle: float) -> FloatArray:
    """(4, 4) rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return T


def robot_from_mjcf(
    source: str | bytes | os.PathLike[str],
    base: str | None = None,
    tip: str | None = None,
    *,
    max_bytes: int = MAX_MJCF_BYTES,
) -> Robot:
    """A serial chain from an MJCF document, compiled by MuJoCo.

    Args:
        source: A file path, or the XML text itself (a string starting with ``<``, or bytes).
        base: The chain's base body; defaults to the world body.
        tip: The tip: a body, or a site (its frame is the tip frame); defaults to the single leaf body
            below ``base`` (when the tree branches, the error lists the candidates).
        max_bytes: Larger documents (and included files) are refused before parsing.

    Returns:
        The chain, with ``q`` in MuJoCo's ``qpos`` convention (a hinge at ``q = ref`` leaves its body as
        written in the document).

    Raises:
        MJCFError: an unreadable, malformed or hostile document, one MuJoCo refuses (its message is
            quoted), or a ball, free or unlimited slide joint on the chain; the message names the source.
        UnknownLinkError: ``base`` or ``tip`` names no body (nor site, for the tip); the message lists them.
        ModelError: ``base`` is not an ancestor of ``tip``, the tip is ambiguous, there is no moving
            joint between them, or MuJoCo is not installed (the message names the extra).
        InvalidParameter: ``max_bytes`` is not positive.
    """
    from robustik.model.robot import Joint, Robot

    if not isinstance(max_bytes, int) or max_bytes <= 0:
        raise InvalidParameter(f"max_bytes must be a positive integer, got {max_bytes!r}")
    data, label = _read(source, max_bytes, MJCFError, "MJCF")
    path = None if label in ("<string>", "<bytes>") else Path(source)  # type: ignore[arg-type]
    _check_includes(data, path, label, max_bytes)
    mujoco = import_mujoco()
    model = _compile(mujoco, data, path, label)

    def name_of(kind: Any, i: int, fallback: str) -> str:
        return mujoco.mj_id2name(model, kind, i) or f"{fallback}{i}"

    bodies = [name_of(mujoco.mjtObj.mjOBJ_BODY, i, "body") for i in range(model.nbody)]
    sites = [name_of(mujoco.mjtObj.mjOBJ_SITE, i, "site") for i in range(model.nsite)]
    parent = [int(p) for p in model.body_parentid]

    def unknown(which: str, value: object, names: list[str]) -> UnknownLinkError:
        text = value if isinstance(value, str) else repr(value)
        close = difflib.get_close_matches(text, names, n=3) if isinstance(value, str) else []
        hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
        return UnknownLinkError(
            f"{label}: {which} {_short(text)} is not in the model{hint}; its {len(names)} "
            f"{'bodies and sites' if which == 'tip' else 'bodies'} are: {_names(names)}"
        )

    if base is None:
        base_id = 0
    elif isinstance(base, str) and base in bodies:
        base_id = bodies.index(base)
    else:
        raise unknown("base body", base, bodies)
    site_id = -1
    if tip is None:
        below = {i for i in range(model.nbody) if _is_below(parent, i, base_id)}
        leaves = sorted(bodies[i] for i in below if not any(parent[c] == i for c in range(1, model.nbody)))
        if not leaves:
            raise ModelError(
                f"{label}: no body hangs below the base body {bodies[base_id]!r}, so there is no chain"
            )
        if len(leaves) > 1:
            raise ModelError(
                f"{label}: the tree branches below {bodies[base_id]!r} into {len(leaves)} leaves; "
                f"choose tip= among {_names(leaves)}"
            )
        tip_id = bodies.index(leaves[0])
    elif isinstance(tip, str) and tip in bodies:
        tip_id = bodies.index(tip)
    elif isinstance(tip, str) and tip in sites:
        site_id = sites.index(tip)
        tip_id = int(model.site_bodyid[site_id])
    else:
        raise unknown("tip", tip, bodies + sites)
    if tip_id == base_id and site_id < 0:
        raise ModelError(f"{label}: base and tip are the same body {bodies[base_id]!r}; there is no chain")
    if not _is_below(parent, tip_id, base_id) and tip_id != base_id:
        hint = "; it is the other way round: swap base and tip" if _is_below(parent, base_id, tip_id) else ""
        raise ModelError(f"{label}: base body {bodies[base_id]!r} is not an ancestor of tip {tip!r}{hint}")
    path_ids = []
    cur = tip_id
    while cur != base_id:
        path_ids.append(cur)
        cur = parent[cur]
    path_ids.reverse()

    joints: list[Joint] = []
    pending = np.eye(4)  # since the last moving joint's moving frame
    anchors: list[tuple[int, np.ndarray]] = [(0, np.eye(4))]  # each chain body's place on the chain
    for b in path_ids:
        pending = pending @ _quat_matrix(mujoco, model.body_pos[b], model.body_quat[b])
        for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b] + model.body_jntnum[b])):
            name = name_of(mujoco.mjtObj.mjOBJ_JOINT, j, "joint")
            kind = int(model.jnt_type[j])
            where = f"joint {_short(name)} (body {_short(bodies[b])})"
            if kind not in (_SLIDE, _HINGE):
                raise MJCFError(
                    label,
                    f"{where} is a {_KINDS.get(kind, str(kind))} joint; only hinge and slide joints can be "
                    "part of a serial chain (choose a base and tip that avoid it)",
                )
            axis = np.array(model.jnt_axis[j], dtype=float)
            anchor = np.array(model.jnt_pos[j], dtype=float)
            ref = float(model.qpos0[model.jnt_qposadr[j]])
            limited = bool(model.jnt_limited[j])
            lower, upper = (float(x) for x in model.jnt_range[j]) if limited else (-math.inf, math.inf)
            if kind == _HINGE:
                origin = pending @ _translation(anchor) @ _axis_angle(axis, -ref)
                jtype = "revolute" if limited else "continuous"
            else:
                if not limited:
                    raise MJCFError(
                        label, f'{where}: a slide joint on the chain needs a range (range="lower upper")'
                    )
                origin = pending @ _translation(anchor - ref * axis)
                jtype = "prismatic"
            try:
                joints.append(Joint(name, jtype, origin, axis, lower, upper))  # type: ignore[arg-type]
            except (ModelError, InvalidParameter) as exc:
                raise MJCFError(label, str(exc)) from None
            pending = _translation(-anchor)
        anchors.append((len(joints), pending.copy()))  # the body's frame after its joints
    if site_id >= 0:
        pending = pending @ _quat_matrix(mujoco, model.site_pos[site_id], model.site_quat[site_id])
        anchors.append((len(joints), pending.copy()))
    if not joints:
        raise ModelError(
            f"{label}: no hinge or slide joint between {bodies[base_id]!r} and {tip!r}; the chain cannot move"
        )
    links = [bodies[base_id], *(bodies[b] for b in path_ids)]
    if site_id >= 0:
        links.append(sites[site_id])
    name = bytes(model.names).split(b"\0", 1)[0].decode("utf-8", errors="replace") or "mjcf_robot"
    return Robot(joints, pending, name=name, links=links, link_anchors=anchors)


def _is_below(parent: list[int], body: int, ancestor: int) -> bool:
    """Whether ``body`` lies strictly below ``ancestor`` in MuJoCo's body tree."""
    while body != 0:
        body = parent[body]
        if body == ancestor:
            return True
    return False
