"""The take: positions of facial points over time, with what is known about them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from offline.errors import TakeError

MAX_FPS = 10_000.0  # frames per second at most (optical capture runs at up to 2000; above this is a broken file)


@dataclass
class Take:
    """A recorded (or synthetic) facial performance.

    Attributes
    ----------
    positions : (T, N, 3) float64
        Point positions per frame, in the file's units. Non-finite values are missing samples.
    fps : float
        Frame rate in frames per second, at most `MAX_FPS`.
    names : list[str] | None
        One name per point, or None (points are then called by their index).
    units : str
        Length unit of the positions ("cm", "mm", "m", "px" or ""), or "weight" for a take of blendshape weights
        (`offline.blendshapes.take_of`: channel ``n`` is the point ``(w_n, 0, 0)``).
    faces : (F, 3) int | None
        Mesh triangles (point indices), when the points are mesh vertices.
    source : str | None
        Where the take came from (a path), used in error messages.
    meta : dict
        What the reader knew: ``format``, ``fps_from`` and the format's own keys (a take of weights: ``kind ==
        "weights"`` and its ``weight_take``).
    """

    positions: np.ndarray
    fps: float
    names: list[str] | None = None
    units: str = ""
    faces: np.ndarray | None = None
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions)
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise TakeError(self.source, f"positions must have shape (T, N, 3), got {positions.shape}")
        if positions.shape[0] == 0:
            raise TakeError(self.source, "the take has no frames")
        if positions.shape[1] == 0:
            raise TakeError(self.source, "the take has no points")
        if not np.issubdtype(positions.dtype, np.number):
            raise TakeError(self.source, f"positions must be numeric, got dtype {positions.dtype}")
        self.positions = np.ascontiguousarray(positions, dtype=np.float64)
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0:
            raise TakeError(self.source, f"fps must be a positive number, got {self.fps!r}")
        if fps > MAX_FPS:
            raise TakeError(self.source, f"fps must be at most {MAX_FPS:g}, got {fps:g}")
        self.fps = fps
        if self.names is not None:
            self.names = [str(n) for n in self.names]
            if len(self.names) != positions.shape[1]:
                raise TakeError(self.source, f"{len(self.names)} point names for {positions.shape[1]} points")
            if len(set(self.names)) != len(self.names):
                dup = sorted({n for n in self.names if self.names.count(n) > 1})
                raise TakeError(self.source, f"point names are not unique: {', '.join(dup)}")
        if self.faces is not None:
            faces = np.asarray(self.faces)
            if faces.ndim != 2 or faces.shape[1] != 3:
                raise TakeError(self.source, f"faces must have shape (F, 3), got {faces.shape}")
            if faces.size and (faces.min() < 0 or faces.max() >= positions.shape[1]):
                raise TakeError(self.source, "faces name points that do not exist")
            self.faces = faces.astype(np.int64)

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def points(self) -> int:
        return int(self.positions.shape[1])

    def point_name(self, n: int) -> str:
        """The name of point `n` for messages: its name, else `#n`."""
        return self.names[n] if self.names is not None else f"#{n}"

    def resolve_points(self, refs: list[str] | str) -> np.ndarray:
        """Indices of points given by names or indices (a comma-separated string or a list)."""
        if isinstance(refs, str):
            refs = [r.strip() for r in refs.split(",") if r.strip()]
        out = []
        for r in refs:
            r = str(r)
            if self.names is None and r.startswith("#"):  # as messages name an unnamed point
                r = r[1:]
            if self.names is not None and r in self.names:
                out.append(self.names.index(r))
            elif r.lstrip("-").isdigit() and 0 <= int(r) < self.points:
                out.append(int(r))
            else:
                known = ", ".join(self.names[:8]) + ", ..." if self.names else f"0..{self.points - 1}"
                raise TakeError(self.source, f"no point {r!r} (points are {known})")
        return np.asarray(out, dtype=np.int64)
