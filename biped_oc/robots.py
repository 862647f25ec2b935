"""Robot descriptions: the shipped planar bipeds by name, and ``example-robot-data``.

Shipped robots (:func:`load_robot`, the ``--robot`` option of every command):

* ``"paper"``: the paper's five-link biped, Table I (``urdf/five_link_biped.urdf``);
* ``"rabbit"``: RABBIT (``urdf/rabbit.urdf``), with its motors' reflected inertia;
* ``"rabbit-no-armature"``: the same links without it;

any other value is read as the path of a URDF of the same topology
(:meth:`biped_oc.model.Biped.from_urdf` checks it).

RABBIT is the five-link point-foot biped of Chevallereau et al., "RABBIT: a testbed for
advanced control theory" (IEEE Control Systems Magazine, 2003) and Westervelt, Grizzle,
Chevallereau, Choi, Morris, *Feedback Control of Dynamic Bipedal Robot Locomotion* (2007),
with their published parameters: torso 12 kg, 0.625 m, centre of mass 0.24 m above the
hip, 1.33 kg m^2; femur 6.8 kg, 0.4 m, 0.11 m below the hip, 0.47 kg m^2; tibia 3.2 kg,
0.4 m, 0.24 m below the knee, 0.20 kg m^2 (inertias about the link's centre of mass).
Its four motors (rotor 3.32e-4 kg m^2, gear ratio 50) add a reflected inertia of
:data:`RABBIT_ARMATURE` ``= 3.32e-4 * 50**2 = 0.83`` kg m^2 on each actuated joint (Pinocchio's
armature). ``"rabbit"`` includes it, as the real robot has it; ``"rabbit-no-armature"`` (or
``load_robot("rabbit", armature=0.0)``, which gets that name) leaves it out. The armature
is part of the robot's digest, so gaits and designs of the two are not interchangeable.
RABBIT studies bound the motor torques to 100 N m (:data:`RABBIT_TORQUE_BOUND`).

The rest of this module locates robot descriptions shipped by ``example-robot-data``.

``example-robot-data`` 6.0.0 on PyPI ships data only, no Python module (there is no
``import example_robot_data``). Its files live under the installed distribution's
``share/example-robot-data/robots/`` folder (``cmeel.prefix/share/...`` for the pip
wheel), one ``<name>_description/`` folder per robot with the URDF in ``robots/`` or
``urdf/``. The URDFs reference meshes as
``package://example-robot-data/robots/<name>_description/meshes/...``, so Pinocchio
needs the ``share`` folder among its ``package_dirs``.

Example::

    import pinocchio as pin
    from biped_oc.robots import example_robot_urdf

    urdf, package_dirs = example_robot_urdf("bolt")
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())

The five-link biped of the paper does not use this module: it ships its own URDF
(:func:`biped_oc.model.default_urdf`). This module is for running the generic parts
of the model layer (:func:`biped_oc.model.contact_impulse`, ...) on other robots.
"""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path, PurePosixPath

import numpy as np

from .exceptions import ModelError

RABBIT_ROTOR_INERTIA = 3.32e-4
"""RABBIT's rotor inertia [kg m^2]."""
RABBIT_GEAR_RATIO = 50.0
"""RABBIT's gear ratio (every actuated joint)."""
RABBIT_ARMATURE = RABBIT_ROTOR_INERTIA * RABBIT_GEAR_RATIO**2
"""RABBIT's reflected rotor inertia on each actuated joint [kg m^2]: ``3.32e-4 * 50**2 = 0.83``."""
RABBIT_TORQUE_BOUND = 100.0
"""Motor torque bound [N m] used in RABBIT studies."""

#: Shipped robots: name -> (URDF file in ``urdf/``, keyword arguments of :class:`~biped_oc.model.Biped`).
SHIPPED = {
    "paper": ("five_link_biped.urdf", {}),
    "rabbit": ("rabbit.urdf", {"armature": RABBIT_ARMATURE}),
    "rabbit-no-armature": ("rabbit.urdf", {"armature": 0.0}),
}
DEFAULT_ROBOT = "paper"


def shipped_robots() -> list[str]:
    """Names of the robots shipped with the package."""
    return list(SHIPPED)


def load_robot(spec=DEFAULT_ROBOT, **kwargs):
    """A :class:`~biped_oc.model.Biped` from a shipped robot's name or a URDF path.

    Args:
        spec: a name of :data:`SHIPPED`, a path to a ``.urdf`` file, or a ``Biped`` (returned as is).
        **kwargs: environment and options of :class:`~biped_oc.model.Biped` (slope, force, mu,
            armature), overriding the shipped robot's. A shipped robot given another armature is
            named after the shipped robot that has it (``load_robot("rabbit", armature=0.0).name ==
            "rabbit-no-armature"``), or ``"<robot>-armature-<value>"``, unless ``name`` is given.

    Raises:
        ModelError: an unknown name, a missing file or a URDF of the wrong topology.
    """
    from .model import Biped, urdf_dir

    if isinstance(spec, Biped):
        return spec
    name = str(spec)
    if name in SHIPPED:
        fname, opts = SHIPPED[name]
        merged = {**opts, **kwargs}
        merged.setdefault("name", _shipped_name(name, merged.get("armature", 0.0)))
        return Biped(urdf_dir() / fname, **merged)
    path = Path(name)
    if path.suffix.lower() != ".urdf" and not path.exists():
        raise ModelError(f"unknown robot {name!r}: give a shipped robot ({', '.join(SHIPPED)}) or the path of a .urdf file")
    return Biped.from_urdf(path, **kwargs)


def _same_armature(a, b) -> bool:
    try:
        return bool(np.array_equal(np.broadcast_to(np.asarray(a, dtype=float), (4,)),
                                   np.broadcast_to(np.asarray(b, dtype=float), (4,))))
    except (TypeError, ValueError):  # a malformed armature: Biped reports it
        return False


def _shipped_name(name: str, armature) -> str:
    """Name of shipped robot ``name`` loaded with ``armature``: its own if the armature is the shipped
    one, else that of the shipped robot with the same URDF and this armature (``"rabbit"`` with
    ``armature=0`` is ``"rabbit-no-armature"``), else ``"<robot>-armature-<value>"``. Gait and design files
    record the name, and a shipped name is reloaded with its shipped armature."""
    fname, opts = SHIPPED[name]
    if _same_armature(opts.get("armature", 0.0), armature):
        return name
    for other, (f, o) in SHIPPED.items():
        if f == fname and _same_armature(o.get("armature", 0.0), armature):
            return other
    base = next(other for other, (f, _) in SHIPPED.items() if f == fname)
    try:
        a = np.asarray(armature, dtype=float).ravel()
        tag = f"{a[0]:g}" if a.size and np.all(a == a[0]) else "custom"
    except (TypeError, ValueError):
        tag = "custom"
    return f"{base}-armature-{tag}"


DISTRIBUTION = "example-robot-data"
"""Name of the distribution on PyPI."""

_MARKER = ("share", "example-robot-data", "robots")
_SUBFOLDERS = ("robots", "urdf")
_SUFFIXES = ("_description", "_data")


def example_robot_data_dir() -> Path:
    """Folder ``.../share/example-robot-data/robots`` of the installed ``example-robot-data``.

    Found from the distribution's file list (``importlib.metadata``), so it works for
    any install prefix layout that keeps ``share/example-robot-data/robots``.

    Returns:
        Absolute path of the ``robots`` folder (it holds one ``<name>_description``
        folder per robot).

    Raises:
        ModelError: ``example-robot-data`` is not installed, or its files are not
            where they are expected.
    """
    try:
        dist = md.distribution(DISTRIBUTION)
    except md.PackageNotFoundError as exc:
        raise ModelError(
            f"the {DISTRIBUTION!r} distribution is not installed: `pip install {DISTRIBUTION}` "
            "(it ships the robot descriptions, e.g. Bolt, as data files)"
        ) from exc
    candidates = []
    for f in dist.files or ():
        parts = PurePosixPath(str(f)).parts
        for i in range(len(parts) - len(_MARKER)):
            if parts[i : i + len(_MARKER)] == _MARKER:
                candidates.append(PurePosixPath(*parts[: i + len(_MARKER)]))
                break
        if candidates:
            break
    candidates.append(PurePosixPath("cmeel.prefix", *_MARKER))  # layout of the pip wheel
    for rel in candidates:
        path = Path(str(dist.locate_file(str(rel)))).resolve()
        if path.is_dir():
            return path
    raise ModelError(
        f"{DISTRIBUTION} {dist.version} is installed but no '{'/'.join(_MARKER)}' folder was found "
        f"(looked for {[str(c) for c in candidates]} under {dist.locate_file('')}): reinstall it"
    )


def available_robots() -> list[str]:
    """Names ``<name>`` of the robot folders shipped (``<name>_description``, ``<name>_data``), sorted."""
    root = example_robot_data_dir()
    names = set()
    for p in root.iterdir():
        for suffix in _SUFFIXES:
            if p.is_dir() and p.name.endswith(suffix):
                names.add(p.name[: -len(suffix)])
    return sorted(names)


def example_robot_urdf(name: str, urdf_file: str | None = None) -> tuple[Path, list[Path]]:
    """URDF of the robot ``name`` from ``example-robot-data`` and Pinocchio's package folders.

    Args:
        name: robot name, e.g. ``"bolt"`` (folder ``bolt_description``), ``"talos"``
            (``talos_data``) or ``"double_pendulum"``.
        urdf_file: file name inside the robot's ``robots/`` or ``urdf/`` folder; default
            ``"<name>.urdf"``. E.g. ``"double_pendulum_simple.urdf"``.

    Returns:
        ``(urdf, package_dirs)``: the absolute path of the URDF and the list of folders to
        pass as ``package_dirs`` to ``pinocchio.buildModelsFromUrdf`` /
        ``RobotWrapper.BuildFromURDF`` so that ``package://`` mesh paths resolve: the
        ``share`` folder (for ``package://example-robot-data/robots/...``) and the
        ``robots`` folder (for ``package://<name>_description/...``).

    Raises:
        ModelError: the distribution is missing, or it has no such robot or file (the
            message lists what is available).
    """
    root = example_robot_data_dir()
    fname = urdf_file if urdf_file is not None else f"{name}.urdf"
    folders = [root / f"{name}{suffix}" for suffix in _SUFFIXES] + [root / name]
    existing = [d for d in folders if d.is_dir()]
    if not existing:
        raise ModelError(f"example-robot-data has no robot {name!r}; available: {', '.join(available_robots())}")
    for d in existing:
        for sub in _SUBFOLDERS:
            path = d / sub / fname
            if path.is_file():
                return path, [root.parent.parent, root]
    found = sorted(str(p.relative_to(root)) for d in existing for p in d.rglob("*.urdf"))
    raise ModelError(f"robot {name!r} has no URDF named {fname!r}; its URDF files: {found}")
