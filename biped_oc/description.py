"""A user's URDF, read with ``yourdfpy`` and checked before Pinocchio reads it.

Pinocchio builds a model from almost any URDF and a wrong one shows up later as a joint index
or a missing mass. :func:`check_urdf` reads the file's elements with ``yourdfpy`` (a
URDF parser of its own, independent of Pinocchio's urdfdom) and raises a
:class:`~biped_oc.exceptions.ModelError` that names the offending link or joint:

* the file is not URDF XML, or an element lacks a required attribute;
* a joint names a link that does not exist; a link is the child of two joints; joints that
  close a loop; more than one root link;
* a movable joint that is not revolute (or continuous) about ``+y`` (axis ``0 1 0``);
* a link moved by a joint without an ``<inertial>`` element, with a mass that is not positive,
  or with a negative inertia;
* a link with two moving children (the chain must be serial), or not five movable joints.

The geometric checks of a five-link biped (identical legs, straight links, the frames
``swing_foot`` and ``torso_top``) follow on Pinocchio's model (:func:`biped_oc.model.Biped`).
The shipped URDFs pass this check (``tests/test_description.py``); :class:`~biped_oc.model.Biped`
runs it on every other file.
"""

from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path

import numpy as np

from .exceptions import ModelError

MOVABLE = ("revolute", "continuous", "prismatic", "floating", "planar")
"""URDF joint types that move (``fixed`` does not)."""
N_JOINTS = 5


def _read(path: Path):
    """The ``yourdfpy.URDF`` of ``path`` (no meshes, no scene graph), or a :class:`ModelError`
    with what its parser said."""
    import xml.etree.ElementTree as ET

    import yourdfpy

    try:  # yourdfpy's parser recovers from broken XML: refuse it first
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"cannot load {path}: not well-formed XML ({exc})") from exc
    if root.tag != "robot":
        raise ModelError(f"cannot load {path}: not a URDF document (its root element is <{root.tag}>, not <robot>)")
    said = io.StringIO()
    handler = logging.StreamHandler(said)
    log = logging.getLogger("yourdfpy")
    log.addHandler(handler)
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, build_collision_scene_graph=False,
                                      load_meshes=False, load_collision_meshes=False)
    except KeyError as exc:
        raise ModelError(f"cannot load {path}: an element lacks its required attribute {exc}") from exc
    except Exception as exc:  # lxml's syntax errors, yourdfpy's TypeError on a document it cannot read
        text = " ".join(said.getvalue().split()) or str(exc)
        raise ModelError(f"cannot load {path}: not a URDF document ({text})") from exc
    finally:
        log.removeHandler(handler)
    return urdf


def _inertial_problem(link) -> str | None:
    inertial = link.inertial
    if inertial is None:
        return "has no <inertial> element (a link a joint moves needs its mass)"
    if inertial.mass is None or not inertial.mass > 0:
        return f"has mass {inertial.mass!r}: it must be positive"
    I = np.asarray(inertial.inertia, dtype=float) if inertial.inertia is not None else np.zeros((3, 3))
    if not np.all(np.isfinite(I)) or np.any(np.linalg.eigvalsh((I + I.T) / 2) < -1e-12):
        return f"has a negative or non-finite inertia (diagonal {np.diag(I).tolist()} kg m^2)"
    return None


def check_urdf(path) -> None:
    """Raise :class:`ModelError` naming the link or joint unless ``path`` describes a serial chain
    of five revolute joints about ``+y`` from one root link, every moving link with a positive
    mass (see the module docstring)."""
    path = Path(path)
    robot = _read(path).robot
    links = {link.name: link for link in robot.links}
    parent_of: dict[str, str] = {}
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ModelError(f"{path.name}: joint {j.name!r} names link {end!r}, which the URDF does not define "
                                 f"(its links: {', '.join(links)})")
        if j.child in parent_of:
            raise ModelError(f"{path.name}: link {j.child!r} is the child of two joints, {parent_of[j.child]!r} and "
                             f"{j.name!r}: a URDF is a tree")
        parent_of[j.child] = j.name
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        why = "none: the joints close a loop" if not roots else ", ".join(map(repr, roots))
        raise ModelError(f"{path.name}: a robot has one root link (the stance foot); this URDF has {why}")
    reached, todo = {roots[0]}, [roots[0]]
    while todo:
        here = todo.pop()
        for j in robot.joints:
            if j.parent == here and j.child not in reached:
                reached.add(j.child)
                todo.append(j.child)
    if len(reached) != len(links):
        lost = sorted(set(links) - reached)
        parent_link = {j.child: j.parent for j in robot.joints}
        seen, here = [], lost[0]
        while here not in seen:  # every unreached link has a parent: follow them round the loop
            seen.append(here)
            here = parent_link[here]
        loop = [parent_of[n] for n in seen[seen.index(here):]]
        raise ModelError(f"{path.name}: joints {sorted(loop)} close a loop: links {lost} are not reached from the "
                         f"root link {roots[0]!r}")
    moving = [j for j in robot.joints if j.type in MOVABLE]
    if len(moving) != N_JOINTS:
        raise ModelError(f"{path.name}: expected 5 movable joints (stance ankle, stance knee, stance hip, swing hip, "
                         f"swing knee), the URDF has {len(moving)} movable joints: {[j.name for j in moving]}")
    for j in moving:
        if j.type not in ("revolute", "continuous"):
            raise ModelError(f"{path.name}: joint {j.name!r} is {j.type}; every joint must be revolute about +y "
                             "(axis 0 1 0) for a robot in the x-z plane")
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        if not np.allclose(axis / np.linalg.norm(axis), (0.0, 1.0, 0.0)):
            raise ModelError(f"{path.name}: joint {j.name!r} turns about axis {axis.tolist()}; every joint must be "
                             "revolute about +y (axis 0 1 0) for a robot in the x-z plane")
    for name in links:
        children = [j.name for j in moving if j.parent == name]
        if len(children) > 1:
            raise ModelError(f"{path.name}: link {name!r} has {len(children)} moving children (joints {children}): "
                             "the chain must be serial")
    for j in moving:
        problem = _inertial_problem(links[j.child])
        if problem:
            raise ModelError(f"{path.name}: link {j.child!r} (moved by joint {j.name!r}) {problem}")
