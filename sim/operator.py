"""The simulated operator: puts the scene's board in its seeded poses in the world, takes the
object off the plate and puts it back."""

from __future__ import annotations

from sim.world import World


class SimulatedOperator:
    """Places the board instantly; pose ``i`` is the scene's ``board_poses[i]``. The object
    goes back exactly where it stood (a person would move it a little: the empty part is shot
    before the object is placed, so nothing depends on that)."""

    def __init__(self, world: World, poses: int) -> None:
        self.world = world
        self.poses = poses
        self.placed: list[int] = []

    def place_board(self, pose: int, total: int) -> None:
        """Show the board in pose ``pose``."""
        if pose >= self.poses:
            raise ValueError(f"the scene has {self.poses} board poses, asked for pose {pose}")
        with self.world.lock:
            self.world.board_pose = pose
        self.placed.append(pose)

    def remove_board(self) -> None:
        """Take the board out of sight."""
        with self.world.lock:
            self.world.board_pose = None

    def remove_object(self) -> None:
        """Take the object off the plate."""
        with self.world.lock:
            self.world.object_present = False

    def place_object(self) -> None:
        """Put the object back on the plate."""
        with self.world.lock:
            self.world.object_present = True
