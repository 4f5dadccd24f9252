"""The person at the rig: asked to place the calibration board for intrinsics shots, and to
take the object off the plate for the empty part (its silhouettes) and put it back after."""

from __future__ import annotations

from typing import Protocol


class Operator(Protocol):
    """Whoever moves the board; the engine waits for each call to return."""

    def place_board(self, pose: int, total: int) -> None:
        """Put the board in the next pose (``pose`` of ``total``) and confirm."""

    def remove_board(self) -> None:
        """Take the board away before the turntable parts."""

    def remove_object(self) -> None:
        """Take the object off the plate (the empty part shoots the plate alone)."""

    def place_object(self) -> None:
        """Put the object on the plate for the parts after the empty one."""


class ConsoleOperator:
    """Asks on the terminal and waits for Enter."""

    def place_board(self, pose: int, total: int) -> None:
        """Prompt for a board pose."""
        input(f"Place the ChArUco board in pose {pose + 1} of {total} (a new angle and "
              "distance, all of it in view), then press Enter: ")

    def remove_board(self) -> None:
        """Prompt to clear the view."""
        input("Remove the board from the camera's view, then press Enter: ")

    def remove_object(self) -> None:
        """Prompt to clear the plate."""
        input("Take the object off the turntable (leave the spheres and the plate as they "
              "are), then press Enter: ")

    def place_object(self) -> None:
        """Prompt to put the object on the plate."""
        input("Put the object on the turntable, then press Enter: ")
