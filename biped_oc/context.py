"""The context of a study: one robot, its gait and its designs, passed explicitly everywhere.

Every stage of the outer layer (optimization, walking studies, the reproduction, the
command line) and every worker (process pool or dask) is given a :class:`Context`;
nothing below the public entry points builds a robot or loads a gait on its own. A
context is checked when it is made: the gait must be the one designed for the robot
(:meth:`biped_oc.gait.Gait.load` checks the digests) and the designs must have been made
for that gait.

A context pickles cheaply: the robot is rebuilt from its URDF path, and a gait is rebuilt
once per worker process and thread and then taken from a cache
(:meth:`biped_oc.gait.Gait.__reduce__`), so workers receive the context with every task.
"""

from __future__ import annotations

from dataclasses import dataclass

from .design import Design, DesignFile, resolve, shipped_designs
from .exceptions import StateError
from .gait import Gait
from .model import Biped


@dataclass(frozen=True)
class Context:
    """Robot, gait and (optionally) a design file.

    Attributes:
        robot: the plant and the controller's nominal model (its environment: slope, push).
        gait: the desired periodic gait, designed for ``robot``.
        designs: named designs for this gait (None: only explicit designs can be used).
    """

    robot: Biped
    gait: Gait
    designs: DesignFile | None = None

    @classmethod
    def load(cls, robot="paper", gait=None, designs=None, *, allow_mismatch: bool = False) -> "Context":
        """Build and check a context (the command line's ``--robot``, ``--gait``, ``--design``).

        Args:
            robot: a shipped robot's name, a URDF path or a :class:`~biped_oc.model.Biped`.
            gait: a gait file, a :class:`~biped_oc.gait.Gait`, or None for the gait shipped
                for the robot.
            designs: a design file (path or :class:`~biped_oc.design.DesignFile`), or None for
                the designs shipped for the robot when the gait is the shipped one (else none).
            allow_mismatch: accept a gait or designs recorded for another robot or gait (warnings).
        """
        from .robots import load_robot

        robot = load_robot(robot)
        if gait is None:
            gait_obj = Gait.default(robot)
        elif isinstance(gait, Gait):
            gait_obj = gait
            if gait.robot.digest() != robot.digest() and not allow_mismatch:
                from .exceptions import IdentityError

                raise IdentityError(f"the gait was built on robot {gait.robot.name!r}, not on {robot.name!r}",
                                    expected=robot.digest(), found=gait.robot.digest())
        else:
            gait_obj = Gait.load(gait, robot, allow_mismatch=allow_mismatch)
        if designs is None:
            try:
                files = shipped_designs(robot)
            except StateError:
                files = None
            if files is not None and files.gait_digest != gait_obj.digest():
                files = None  # the shipped designs belong to the shipped gait only
        else:
            files = designs if isinstance(designs, DesignFile) else DesignFile.load(designs)
            if files.gait_digest is not None and files.gait_digest != gait_obj.digest() and not allow_mismatch:
                from .exceptions import IdentityError

                raise IdentityError(
                    f"{files.source} was made for another gait (digest {files.gait_digest[:12]}) than the one in use "
                    f"(digest {gait_obj.digest()[:12]}): pass the gait it was optimized on (--gait FILE)",
                    expected=gait_obj.digest(), found=files.gait_digest)
        return cls(robot, gait_obj, files)

    def design(self, case: int = 2, which="default") -> Design:
        """The named design for ``case`` from this context's designs, a design file
        (``"FILE.json[:NAME]"``) or a :class:`~biped_oc.design.Design` (returned as is)."""
        if isinstance(which, Design):
            return which
        text = str(which)
        if text.split(":")[0].endswith(".json"):
            return resolve(text, case, self.robot)
        if self.designs is None:
            raise StateError(f"no designs are known for this gait of robot {self.robot.name!r}: give a design file "
                             "(--design FILE) made by `biped-oc optimize` on this gait")
        return self.designs.get(text, case)

    def controller(self, case: int = 2, which="default", **overrides):
        """The controller of a design (``overrides`` replace design fields, e.g. ``Kp=400.0``)."""
        from .controller import Controller

        design = self.design(case, which)
        if overrides:
            design = design.with_(**overrides)
        return Controller.from_design(self.robot, self.gait, design)
