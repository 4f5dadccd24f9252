"""The simulated operator: puts the scene's board in its seeded poses in the world."""

from __future__ import annotations

from sim.world import World


class SimulatedOperator:
    """Places the board instantly; pose ``i`` is the scene's ``board_poses[i]``."""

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
