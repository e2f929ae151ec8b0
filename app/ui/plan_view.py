"""The MPC planner's plan, drawn ahead of the robot: the base frame it predicts at a few times between now and the
target, at the base (the plan turns the base about its centre of mass; where the base goes is not planned), the
last one labelled. Shared by every browser, as the capsules are; `Show plan` hides it."""

from __future__ import annotations

import numpy as np
import viser

from app.model.frames import wxyz_from_rotation

FRAMES = 5  # PlannerView.attitudes' count (app.planner.closed_loop.PlanningController.preview)


class PlanLayer:
    def __init__(self, server: viser.ViserServer, root: str = "/plan"):
        self.frames = [server.scene.add_frame(f"{root}/{k}", axes_length=0.26 + 0.015 * k, axes_radius=0.003,
                                              origin_radius=0.0, visible=False) for k in range(FRAMES)]
        self.label = server.scene.add_label(f"{root}/{FRAMES - 1}/label", "plan", position=(0.0, 0.36, 0.0),
                                            visible=False)
        self.visible = True
        self.shown = 0  # frames on screen now

    def set_visible(self, visible: bool) -> None:
        self.visible = visible
        if not visible:
            self._show(0)

    def update(self, base_position: np.ndarray, attitudes: np.ndarray | None) -> None:
        """The predicted frames (k x 3 x 3), or none (no plan in force)."""
        n = 0 if attitudes is None or not self.visible else min(len(attitudes), FRAMES)
        for k in range(n):
            self.frames[k].position = base_position
            self.frames[k].wxyz = wxyz_from_rotation(attitudes[k])
        self._show(n)

    def _show(self, n: int) -> None:
        if n == self.shown:
            return
        for k, frame in enumerate(self.frames):
            frame.visible = k < n
        self.label.visible = n == FRAMES
        self.shown = n
