"""Robot descriptions: the shipped planar bipeds by name, and ``example-robot-data``.

Shipped robots (:func:`load_robot`, the ``--robot`` option of every command):

* ``"paper"``: the paper's five-link biped, Table I (``urdf/five_link_biped.urdf``);

any other value is read as the path of a URDF of the same topology
(:meth:`biped_oc.model.Biped.from_urdf` checks it).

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

from .exceptions import ModelError

#: Shipped robots: name -> (URDF file in ``urdf/``, keyword arguments of :class:`~biped_oc.model.Biped`).
SHIPPED = {
    "paper": ("five_link_biped.urdf", {}),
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
            armature), overriding the shipped robot's.

    Raises:
        ModelError: an unknown name, a missing file or a URDF of the wrong topology.
    """
    from .model import Biped, urdf_dir

    if isinstance(spec, Biped):
        return spec
    name = str(spec)
    if name in SHIPPED:
        fname, opts = SHIPPED[name]
        return Biped(urdf_dir() / fname, **{"name": name, **opts, **kwargs})
    path = Path(name)
    if path.suffix.lower() != ".urdf" and not path.exists():
        raise ModelError(f"unknown robot {name!r}: give a shipped robot ({', '.join(SHIPPED)}) or the path of a .urdf file")
    return Biped.from_urdf(path, **kwargs)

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
