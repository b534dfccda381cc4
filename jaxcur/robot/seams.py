"""The two seams between the robot loop and hardware (SPEC §4): a camera and an arm.

Coordinates are table coordinates in metres: x right and y away from the arm as seen
on the table, z up from the table surface; yaw is the gripper's rotation about z, in
radians. Every backend (the MuJoCo stand-in, the Katana adapter) implements these.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np

from jaxcur.core.checks import fail


class CameraError(RuntimeError):
    """The camera gave no usable frame."""


class ArmError(RuntimeError):
    """The arm could not carry out a motor primitive."""


class WorkspaceError(ArmError):
    """A target lies outside the arm's workspace; nothing was moved."""


@dataclasses.dataclass(frozen=True)
class Workspace:
    """An axis-aligned box of reachable gripper positions, in table metres."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def __post_init__(self) -> None:
        for name, (low, high) in (("x", self.x), ("y", self.y), ("z", self.z)):
            if not low < high:  # a ConfigError (a ValueError): boxes come from config files
                fail(f"workspace.{name}", [low, high], "expected low < high")

    def contains(self, x: float, y: float, z: float) -> bool:
        """Whether the point lies inside the box (bounds included)."""
        return (
            self.x[0] <= x <= self.x[1]
            and self.y[0] <= y <= self.y[1]
            and self.z[0] <= z <= self.z[1]
        )

    def check(self, x: float, y: float, z: float) -> None:
        """Raises `WorkspaceError` naming the point and the box if it lies outside."""
        if not self.contains(x, y, z):
            raise WorkspaceError(
                f"target (x={x:.4f}, y={y:.4f}, z={z:.4f}) m is outside the workspace "
                f"x in {list(self.x)}, y in {list(self.y)}, z in {list(self.z)}"
            )


# The MuJoCo stand-in's reachable box, and the Katana's default: measure the real one.
DEFAULT_WORKSPACE = Workspace(x=(-0.25, 0.25), y=(-0.35, 0.2), z=(0.0, 0.35))


@runtime_checkable
class Camera(Protocol):
    """The overhead camera (paper §III-B step 1)."""

    def snapshot(self) -> np.ndarray:
        """One RGB uint8 frame of shape `geometry.IMAGE_SHAPE`; raises `CameraError` on failure."""
        ...


@runtime_checkable
class Arm(Protocol):
    """The motor primitives of paper §III-B step 7, in table coordinates (metres), and the
    arm's lifecycle: `connect` before the first primitive, `close` at the end of any run,
    `shutdown` only when the operator asks for the motors off.

    Each primitive checks the workspace before moving and raises `WorkspaceError`
    (nothing moved) or `ArmError` (the move failed). A backend never powers the arm down
    on an error: the arm holds where it is, and the play loop stops with its state saved.
    """

    workspace: Workspace

    def connect(self) -> None:
        """Opens the connection and checks the arm before the first move; raises `ArmError`
        for an arm that is not fit to play."""
        ...

    def close(self) -> None:
        """Ends the connection with the motors on: the arm holds where it is. Idempotent."""
        ...

    def shutdown(self) -> tuple[float, float, float, float] | None:
        """Parks the arm (`move_out_of_view`), then switches its motors off and closes;
        returns the park pose (x, y, z, yaw) read back, or None where the backend has no
        pose to read. If parking fails the motors stay on and the `ArmError` propagates."""
        ...

    def reach(self, x: float, y: float, z: float, yaw: float) -> None:
        """Moves the open gripper to hover at (x, y, z) with the given yaw."""
        ...

    def move_down(self, z: float) -> None:
        """Lowers the gripper vertically to height z."""
        ...

    def move_up(self, z: float) -> None:
        """Raises the gripper vertically to height z."""
        ...

    def grasp(self) -> bool:
        """Closes the gripper; returns whether a block is now held."""
        ...

    def release(self) -> None:
        """Opens the gripper, letting go of any held block."""
        ...

    def move_out_of_view(self) -> None:
        """Parks the arm where it does not block the overhead camera."""
        ...
