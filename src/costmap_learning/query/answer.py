"""The costmap answer (SPEC 4.3): plain, immutable data that adapters translate without logic of their own.

Frames and conventions
----------------------
All positions are in the frame of the demonstrations (the map frame of the kitchen), in metres; yaws are
radians in (-pi, pi].

Raster convention: cell ``values[row, col]`` covers
``x in [bottom_left.x + col * resolution, bottom_left.x + (col + 1) * resolution)`` and
``y in [bottom_left.y + row * resolution, bottom_left.y + (row + 1) * resolution)``. Rows run along +y,
columns along +x; the array is stored row-major, so the flat index is ``row * columns + col``. Each value is the
mixture density at the cell's centre, zero in cells that overlap no component's 3-sigma box, scaled so the
maximum is 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from costmap_learning.circular import wrap_angles
from costmap_learning.errors import NoFreePlacementError, QueryError

__all__ = [
    "Box",
    "Component",
    "CostmapAnswer",
    "Dropped",
    "IgnoredObject",
    "Orientation",
    "PoseExclusion",
    "Raster",
    "Relation",
    "Step",
    "density_grid",
]


MAX_RESOLUTION = 1.0
"""Coarsest raster cell, metres; a coarser grid would not resolve a table at all."""

MAX_CELLS = 4_000_000
"""Largest raster, in cells (a 0.8 x 2.5 m table at 1 mm is 2 million)."""

MAX_SAMPLES = 1_000_000
"""Most poses one :meth:`CostmapAnswer.sample` call draws (24 MB of poses)."""

SAMPLE_ROUNDS = 50
"""Rounds of rejection sampling before an answer whose poses are nearly all excluded gives up."""


class Step(Enum):
    """The step of the SPEC 4.2 algorithm that produced an answer."""

    STORAGE = "storage"
    ALL = "all"
    CUT = "cut"
    RELATIONAL = "relational"
    FALLBACK = "fallback"


class Box(NamedTuple):
    """An axis-aligned box covering a component's 3-sigma ellipse: bottom-left corner, width and height, metres."""

    x: float
    y: float
    width: float
    height: float


class Orientation(NamedTuple):
    """A component's yaw model: circular mean in (-pi, pi] and wrapped-normal variance, rad^2."""

    mean: float
    variance: float


@dataclass(frozen=True, slots=True)
class Component:
    """One returned mixture component.

    Attributes
    ----------
    index : int
        The component's index in the item's mixture.
    mean : (float, float)
    covariance : ((float, float), (float, float))
    weight : float
        Renormalised over the answer's components (or equal, on request).
    box : Box
    orientation : Orientation
    """

    index: int
    mean: tuple[float, float]
    covariance: tuple[tuple[float, float], tuple[float, float]]
    weight: float
    box: Box
    orientation: Orientation


class Relation(NamedTuple):
    """A relation the algorithm followed: component ``base_component`` of ``base_type`` → ``target_component``."""

    base_type: str
    base_component: int
    target_type: str
    target_component: int


class IgnoredObject(NamedTuple):
    """A placed object that played no part in the answer, and why."""

    object_type: str
    x: float
    y: float
    reason: str


class Dropped(NamedTuple):
    """A component left out of the answer because every pose of its 3-sigma core is excluded, and why.

    ``component`` is its index in the item's mixture, as :attr:`Component.index` (``"index"`` in
    :meth:`CostmapAnswer.to_dict`).
    """

    component: int
    reason: str


class PoseExclusion(Protocol):
    """Which poses an answer's rasters and samples leave out (see :mod:`costmap_learning.query.footprints`)."""

    def blocked(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """Whether each pose (x, y, yaw) of ``poses`` (n, 3) is excluded: shape (n,)."""
        ...


def density_grid(
    means: npt.NDArray[np.float64],
    covariances: npt.NDArray[np.float64],
    weights: npt.NDArray[np.float64],
    boxes: npt.NDArray[np.float64],
    resolution: float,
) -> tuple[tuple[float, float], npt.NDArray[np.float64]]:
    """Sample a Gaussian mixture on the grid covering the union of its boxes.

    Parameters
    ----------
    means : ndarray, shape (k, 2)
    covariances : ndarray, shape (k, 2, 2)
    weights : ndarray, shape (k,)
    boxes : ndarray, shape (k, 4)
        (x, y, width, height) per component.
    resolution : float
        Cell size, metres.

    Returns
    -------
    bottom_left : (float, float)
    values : ndarray, shape (rows, columns)
        See the module docstring for the convention; max 1.
    """
    x0 = float(boxes[:, 0].min())
    y0 = float(boxes[:, 1].min())
    columns = max(1, math.ceil(float((boxes[:, 0] + boxes[:, 2]).max() - x0) / resolution - 1e-9))
    rows = max(1, math.ceil(float((boxes[:, 1] + boxes[:, 3]).max() - y0) / resolution - 1e-9))
    xs = x0 + (np.arange(columns) + 0.5) * resolution
    ys = y0 + (np.arange(rows) + 0.5) * resolution
    # Log densities, shifted by their overall maximum before exponentiating, so that a coarse grid whose
    # cell centres lie far out in the tails still has its peak at 1 instead of underflowing to 0.
    log_terms = []
    inside = np.zeros((rows, columns), dtype=bool)
    for mean, cov, w, box in zip(means, covariances, weights, boxes, strict=True):
        inv = np.linalg.inv(cov)
        log_norm = math.log(max(float(w), 1e-300)) - math.log(2.0 * math.pi * math.sqrt(float(np.linalg.det(cov))))
        dx = (xs - mean[0])[None, :]
        dy = (ys - mean[1])[:, None]
        q = inv[0, 0] * dx * dx + (inv[0, 1] + inv[1, 0]) * dx * dy + inv[1, 1] * dy * dy
        log_terms.append(log_norm - 0.5 * q)
        # A cell belongs to a box when the two overlap.
        in_x = (xs + 0.5 * resolution >= box[0]) & (xs - 0.5 * resolution <= box[0] + box[2])
        in_y = (ys + 0.5 * resolution >= box[1]) & (ys - 0.5 * resolution <= box[1] + box[3])
        inside |= in_y[:, None] & in_x[None, :]
    shift = max(float(t.max()) for t in log_terms)
    values = np.zeros((rows, columns))
    for t in log_terms:
        values += np.exp(t - shift)
    values[~inside] = 0.0
    values /= values.max()
    return (x0, y0), values


@dataclass(frozen=True, eq=False)
class Raster:
    """The answer's density on a grid; see the module docstring for the row and column convention.

    Attributes
    ----------
    resolution : float
    bottom_left : (float, float)
    values : ndarray, shape (rows, columns), read-only, in [0, 1]
    orientations : tuple of Orientation, one per component of the answer
    """

    resolution: float
    bottom_left: tuple[float, float]
    values: npt.NDArray[np.float64]
    orientations: tuple[Orientation, ...]

    @property
    def rows(self) -> int:
        """Cells along +y."""
        return int(self.values.shape[0])

    @property
    def columns(self) -> int:
        """Cells along +x."""
        return int(self.values.shape[1])

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """The (row, column) of the cell that contains (x, y); it may lie outside the grid."""
        return (
            math.floor((y - self.bottom_left[1]) / self.resolution),
            math.floor((x - self.bottom_left[0]) / self.resolution),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: values flat, row-major."""
        return {
            "resolution": self.resolution,
            "bottom_left": list(self.bottom_left),
            "rows": self.rows,
            "columns": self.columns,
            "values": self.values.ravel().tolist(),
            "orientations": [o._asdict() for o in self.orientations],
        }


@dataclass(frozen=True, eq=False)
class CostmapAnswer:
    """A costmap for one object type, given what is already placed.

    Attributes
    ----------
    object_type : str
        The VR type that was answered for.
    group : (kitchen, human, table, context)
    step : Step
    components : tuple of Component
        In increasing order of their index in the item's mixture.
    relations : tuple of Relation
        The relations followed (relational step only).
    ignored : tuple of IgnoredObject
    model_version : int
        The version of the model that answered (:attr:`PlacementModel.version`; 0 for a model fitted once).
    dropped : tuple of Dropped
        Components the algorithm chose but left out because their whole 3-sigma core is excluded (a placed
        object's footprint covers it, or the object would hang off the table).
    exclusion : PoseExclusion, optional
        Poses :meth:`raster` and :meth:`sample` leave out (footprints); not part of the answer's data.
    """

    object_type: str
    group: tuple[str, str, str, str]
    step: Step
    components: tuple[Component, ...]
    relations: tuple[Relation, ...] = ()
    ignored: tuple[IgnoredObject, ...] = ()
    model_version: int = 0
    dropped: tuple[Dropped, ...] = ()
    exclusion: PoseExclusion | None = None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CostmapAnswer):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    @property
    def indices(self) -> tuple[int, ...]:
        """The mixture indices of the returned components."""
        return tuple(c.index for c in self.components)

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        means = np.array([c.mean for c in self.components], dtype=np.float64)
        covs = np.array([c.covariance for c in self.components], dtype=np.float64)
        weights = np.array([c.weight for c in self.components], dtype=np.float64)
        boxes = np.array([tuple(c.box) for c in self.components], dtype=np.float64)
        return means, covs, weights, boxes

    def raster(self, resolution: float = 0.01) -> Raster:
        """The density on a grid of ``resolution`` metres over the union of the boxes."""
        if not (
            isinstance(resolution, (int, float))
            and not isinstance(resolution, bool)
            and math.isfinite(resolution)
            and 0 < resolution <= MAX_RESOLUTION
        ):
            raise QueryError(
                f"raster resolution must be a positive number of metres up to {MAX_RESOLUTION}, got {resolution!r}"
            )
        means, covs, weights, boxes = self._arrays()
        width = float((boxes[:, 0] + boxes[:, 2]).max() - boxes[:, 0].min())
        height = float((boxes[:, 1] + boxes[:, 3]).max() - boxes[:, 1].min())
        cells = (width / resolution + 1.0) * (height / resolution + 1.0)  # float: a tiny resolution gives inf
        if not cells <= MAX_CELLS:
            raise QueryError(
                f"resolution {resolution} m gives {cells:.3g} cells over {width:.2f} x {height:.2f} m, more than "
                f"{MAX_CELLS}; use a coarser resolution"
            )
        bottom_left, values = density_grid(means, covs, weights, boxes, float(resolution))
        if self.exclusion is not None:
            values = self._excluded_cells(bottom_left, values, float(resolution))
        values.setflags(write=False)
        return Raster(float(resolution), bottom_left, values, tuple(c.orientation for c in self.components))

    def _excluded_cells(
        self, bottom_left: tuple[float, float], values: npt.NDArray[np.float64], resolution: float
    ) -> npt.NDArray[np.float64]:
        """``values`` with the cells whose centre pose is excluded set to 0 (the rest rescaled to max 1).

        A cell's pose is its centre with the orientation mean of the component that is most probable there.
        """
        assert self.exclusion is not None
        rows, columns = values.shape
        xs = bottom_left[0] + (np.arange(columns) + 0.5) * resolution
        ys = bottom_left[1] + (np.arange(rows) + 0.5) * resolution
        gx, gy = np.meshgrid(xs, ys)
        xy = np.column_stack([gx.ravel(), gy.ravel()])
        live = values.ravel() > 0.0
        if not live.any():
            return values
        pts = xy[live]
        if len(self.components) == 1 or not getattr(self.exclusion, "yaw_matters", True):
            # One component, or an exclusion blind to yaw (a disc or a point turns into itself): no scores.
            yaws = np.full(pts.shape[0], self.components[0].orientation.mean)
        else:
            means, covs, weights, _ = self._arrays()
            scores = np.empty((pts.shape[0], len(weights)))
            for j in range(len(weights)):
                d = pts - means[j]
                sol = np.linalg.solve(covs[j], d.T).T
                scores[:, j] = (
                    math.log(max(float(weights[j]), 1e-300))
                    - 0.5 * np.log(np.linalg.det(covs[j]))
                    - 0.5 * (np.einsum("ij,ij->i", d, sol))
                )
            yaws = np.array([c.orientation.mean for c in self.components])[np.argmax(scores, axis=1)]
        blocked = np.zeros(xy.shape[0], dtype=bool)
        blocked[live] = self.exclusion.blocked(np.column_stack([pts, yaws]))
        out = values.ravel().copy()
        out[blocked] = 0.0
        top = float(out.max())
        if top > 0.0:
            out /= top
        return out.reshape(values.shape)

    def sample(self, n: int, seed: int | None = None) -> npt.NDArray[np.float64]:
        """Draw ``n`` poses: a component by weight, a position from its Gaussian, a yaw from its orientation model.

        Returns
        -------
        ndarray, shape (n, 3)
            Columns x, y, yaw; yaw wrapped into (-pi, pi]. The same seed gives the same poses.
        """
        return self.sample_with_components(n, seed)[0]

    def sample_with_components(
        self, n: int, seed: int | None = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Like :meth:`sample`, and also the mixture index of the component each pose was drawn from."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= MAX_SAMPLES:
            raise QueryError(f"number of samples must be an integer in 0..{MAX_SAMPLES}, got {n!r}")
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63
        ):
            raise QueryError(f"seed must be None or a non-negative integer below 2**63, got {seed!r}")
        rng = np.random.default_rng(seed)
        if self.exclusion is None or n == 0:
            return self._draw(rng, int(n))
        # Rejection sampling: draw in rounds, keep the poses the exclusion lets through, in drawing order.
        kept_poses: list[npt.NDArray[np.float64]] = []
        kept_components: list[npt.NDArray[np.int64]] = []
        have = drawn = 0
        for _ in range(SAMPLE_ROUNDS):
            if have >= n:
                break
            # The next batch is sized by the share of free poses so far, so a mostly blocked answer still
            # fills up in a few rounds.
            rate = max(have / drawn, 1e-3) if drawn else 0.5
            batch = min(MAX_SAMPLES, max(64, math.ceil(1.5 * (int(n) - have) / rate)))
            poses, components = self._draw(rng, batch)
            free = ~self.exclusion.blocked(poses)
            kept_poses.append(poses[free])
            kept_components.append(components[free])
            have += int(free.sum())
            drawn += batch
        if have < n:
            raise NoFreePlacementError(
                f"no free placement left for {self.object_type}: fewer than {n} of the poses drawn from its "
                f"{len(self.components)} component(s) are clear of the placed objects' footprints and on the table"
            )
        return np.concatenate(kept_poses)[: int(n)], np.concatenate(kept_components)[: int(n)]

    def _draw(self, rng: np.random.Generator, n: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """``n`` poses from the mixture and the index of the component each came from."""
        means, covs, weights, _ = self._arrays()
        which = rng.choice(len(weights), size=int(n), p=weights / weights.sum())
        chol = np.linalg.cholesky(covs)
        z = rng.standard_normal((int(n), 2))
        xy = means[which] + np.einsum("nij,nj->ni", chol[which], z)
        o_mean = np.array([c.orientation.mean for c in self.components])[which]
        o_std = np.sqrt(np.array([c.orientation.variance for c in self.components]))[which]
        yaw = wrap_angles(o_mean + o_std * rng.standard_normal(int(n)))
        return np.column_stack([xy, yaw]), np.array(self.indices, dtype=np.int64)[which]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plain data."""
        kitchen, human, table, context = self.group
        return {
            "object_type": self.object_type,
            "group": {"kitchen": kitchen, "human": human, "table": table, "context": context},
            "step": self.step.value,
            "components": [
                {
                    "index": c.index,
                    "mean": list(c.mean),
                    "covariance": [list(row) for row in c.covariance],
                    "weight": c.weight,
                    "box": {"bottom_left": [c.box.x, c.box.y], "width": c.box.width, "height": c.box.height},
                    "orientation": {"mean": c.orientation.mean, "variance": c.orientation.variance},
                }
                for c in self.components
            ],
            "relations": [r._asdict() for r in self.relations],
            "ignored": [i._asdict() for i in self.ignored],
            "model_version": self.model_version,
            "dropped": [{"index": d.component, "reason": d.reason} for d in self.dropped],
        }
