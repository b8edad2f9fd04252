"""The simulated camera: renders what the wrist camera of the simulated arm sees."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from picker.camera import CameraModel
from picker.interfaces import Clock, Frame
from picker.sim.render import FrameTruth, Lighting, Renderer
from picker.sim.world import World


class SimCamera:
    """Implements :class:`picker.interfaces.Camera` on the renderer.

    Args:
        model: the camera's true intrinsics and distortion (what the renderer uses; a
            controller may be given a perturbed copy).
        world: what is on the table.
        pose: returns ``T_world_camera`` now (e.g. ``lambda: arm.T_world_frame("camera")``).
        clock: stamps the frames.
        seed: lighting and noise are drawn per frame from this seed.
        randomize_lighting: draw lighting per frame from the scene's ranges; else fixed
            neutral lighting with the scene's mean noise.
    """

    #: ``read()`` renders at once; the loop paces itself on the clock.
    paced = False

    def __init__(
        self,
        model: CameraModel,
        world: World,
        pose: Callable[[], np.ndarray],
        clock: Clock,
        seed: int = 0,
        randomize_lighting: bool = True,
    ) -> None:
        self.model = model
        self.world = world
        self._pose = pose
        self._clock = clock
        self._rng = np.random.default_rng(seed)
        self._renderer = Renderer(model)
        self._randomize = randomize_lighting
        self._index = 0
        self._fixed = Lighting.sample(world.scene.lighting, np.random.default_rng(seed))
        self.last_truth: FrameTruth | None = None
        self._frozen: tuple[Frame, FrameTruth] | None = None
        self._freeze_next = False
        self._covered = False

    def freeze(self, on: bool = True) -> None:
        """Fault drill: the camera hangs; from the next ``read()`` on, every read returns
        that same frame (same stamp and index), as a stalled USB camera's driver does."""
        self._freeze_next, self._frozen = on, None

    def cover_fiducials(self, on: bool = True) -> None:
        """Fault drill: cards over every block's fiducials (grey discs of 9 px radius over
        each fiducial in view), until called with ``on=False``."""
        self._covered = on

    @property
    def renderer(self) -> Renderer:
        """The renderer behind the frames, for rendering chosen views (benchmarks, tests)."""
        return self._renderer

    def read(self) -> Frame:
        frame, _ = self.read_with_truth()
        return frame

    def read_with_truth(self) -> tuple[Frame, FrameTruth]:
        """A frame and its ground truth (block poses, fiducial pixels, boxes, labels)."""
        if self._frozen is not None:
            return self._frozen
        lighting = (
            Lighting.sample(self.world.scene.lighting, self._rng)
            if self._randomize
            else self._fixed
        )
        image, truth = self._renderer.render(self.world, self._pose(), lighting)
        if self._covered:
            for b in truth.in_view():
                for u, v in b.fiducials_px:
                    if np.isfinite(u) and np.isfinite(v):
                        cv2.circle(image, (int(u), int(v)), 9, (128, 128, 128), -1)
        frame = Frame(image=image, t=self._clock.now(), index=self._index)
        self._index += 1
        self.last_truth = truth
        if self._freeze_next:
            self._frozen = (frame, truth)
        return frame, truth

    def close(self) -> None:
        pass
