"""The HTTP API's request and response bodies, as pydantic models (so ``/docs`` and ``/openapi.json`` describe them).

The response models mirror the core's ``to_dict()`` output field for field; the costmap answer is the one
documented by ``docs/query.schema.json``. Positions are metres in the frame of the demonstrations, yaws are
radians in (-pi, pi]. The requests only check shapes and sizes; the core checks values (finite, physical,
known names) and its messages are the API's error messages.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "MAX_NAME_CHARS",
    "MAX_PLACED",
    "MAX_ROWS",
    "MAX_SAMPLES",
    "Box",
    "CostmapAnswer",
    "CostmapRequest",
    "DemoAnswer",
    "DemonstrationsAnswer",
    "DemonstrationsRequest",
    "DroppedComponent",
    "Error",
    "GroupInfo",
    "GroupNames",
    "GroupsAnswer",
    "Health",
    "ItemInfo",
    "LocationAnswer",
    "LocationRequest",
    "ModelAnswer",
    "ModelComponent",
    "ModelItem",
    "OrientationModel",
    "Pose",
    "RasterAnswer",
    "RasterRequest",
    "SampledPose",
    "SamplesAnswer",
    "SamplesRequest",
    "Seat",
    "TableInfo",
]

MAX_NAME_CHARS = 256
"""Longest name (type, kitchen, human, table, context, location, method) a request may carry."""

MAX_PLACED = 1000
"""Most placed objects one request may carry."""

MAX_SAMPLES = 10_000
"""Most poses one ``/api/samples`` request draws (about 1 MB of JSON)."""

MAX_ROWS = 10_000
"""Most demonstration rows one ``/api/demonstrations`` request may add (the body is capped at 1 MB anyway)."""

MAX_RESOLUTION = 1.0
"""The coarsest raster resolution a request may ask for, metres."""

Name = Field(default="", max_length=MAX_NAME_CHARS)


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Error(BaseModel):
    """Every error answer: the package's message (or the field that failed validation, and why)."""

    detail: str = Field(description="What was expected, what arrived and what to do.")


class Health(BaseModel):
    """``GET /api/health``."""

    status: Literal["ok"]
    model_version: int = Field(description="Version of the served model; increases with every refit.")
    groups: int = Field(description="Number of (kitchen, human, table, context) groups of the served model.")


class TableInfo(BaseModel):
    """The destination table's rectangle in the map frame, metres (config ``[table]``)."""

    name: str
    x_min: float
    x_max: float
    y_min: float
    y_max: float


class ItemInfo(BaseModel):
    """One learned object type of a group."""

    object_type: str = Field(description="VR type, e.g. SpoonSoup.")
    n_samples: int = Field(description="Training rows of the type in the group.")


class GroupInfo(BaseModel):
    """One (kitchen, human, table, context) group and its learned object types."""

    kitchen: str
    human: str
    table: str
    context: str
    items: list[ItemInfo]


class GroupsAnswer(BaseModel):
    """``GET /api/groups``."""

    groups: list[GroupInfo]
    methods: list[str] = Field(description="Fitting methods the server can answer with (query parameter `method`).")
    table: TableInfo


class ModelComponent(BaseModel):
    """One destination mixture component, with its fitted (not renormalised) weight."""

    mean: list[float] = Field(min_length=2, max_length=2, description="(x, y), metres.")
    covariance: list[list[float]] = Field(description="2x2 row-major covariance of (x, y), m^2.")
    weight: float
    orientation_mean: float = Field(description="Circular mean yaw, rad, in (-pi, pi].")
    orientation_variance: float = Field(description="Wrapped-normal variance of the yaw, rad^2.")


class ModelItem(BaseModel):
    """What was learned for one object type: its destination mixture."""

    components: list[ModelComponent]


class FootprintInfo(BaseModel):
    """An object's outline seen from above: a disc (length = width = diameter) or a rectangle, metres."""

    shape: str = Field(description="'disc' or 'rectangle' (length along the object's yaw, width across it).")
    length: float
    width: float


class Seat(BaseModel):
    """A learned seat: its origin on the table edge and the yaw of its forward axis (into the table)."""

    name: str
    x: float
    y: float
    facing: float = Field(description="Yaw of the seat frame's +x axis, rad.")
    side: str
    n_settings: int
    weight: float


class ModelAnswer(BaseModel):
    """``GET /api/model``: one group's learned destinations, the types' footprints, the seats and the table."""

    group: GroupNames
    method: str
    model_version: int
    items: dict[str, ModelItem]
    footprints: dict[str, FootprintInfo] = Field(description="Per VR type; types without a known size are left out.")
    seats: list[Seat] = Field(description="The group's learned seats (place_settings method; empty otherwise).")
    table: TableInfo


class GroupNames(BaseModel):
    """The group that answered: the names as resolved."""

    kitchen: str
    human: str
    table: str
    context: str


class _Query(_Body):
    object_type: str = Field(min_length=1, max_length=MAX_NAME_CHARS, description="Planner or VR type, any case.")
    kitchen: str = Name
    human: str = Name
    table: str = Name
    context: str = Name
    method: str | None = Field(
        default=None, max_length=MAX_NAME_CHARS, description="Fitting method (default: the server's)."
    )


class LocationRequest(_Query):
    """``POST /api/location``."""

    storage: bool = Field(default=False, description="true: where it is kept; false: where it goes.")


class LocationAnswer(BaseModel):
    """``POST /api/location``: as ``costmap-learning query location`` prints it."""

    requested_type: str
    object_type: str
    group: GroupNames
    storage: bool
    location: str


class Pose(BaseModel):
    """A placed object: its type and position, metres in the data's frame."""

    model_config = ConfigDict(extra="forbid")

    object_type: str = Field(min_length=1, max_length=MAX_NAME_CHARS)
    x: float
    y: float


class CostmapRequest(_Query):
    """``POST /api/costmap``."""

    location: str | None = Field(
        default=None,
        max_length=MAX_NAME_CHARS,
        description="A location name; the type's storage location gives the storage costmap.",
    )
    placed: list[Pose] = Field(default_factory=list, max_length=MAX_PLACED, description="Objects already placed.")
    equal_weights: bool = Field(default=False, description="Give every returned component the same weight.")
    seat: int | None = Field(
        default=None,
        ge=0,
        description="With the place_settings method: answer a setting type for this seat (index into /api/model "
        "seats) only.",
    )


class RasterRequest(CostmapRequest):
    """``POST /api/raster`` and ``/api/raster.png``: a costmap request and the grid to sample it on.

    Without a window the grid covers the union of the components' 3-sigma boxes. With ``x_min`` .. ``y_max``
    (all four) it covers that window instead, on the same cell alignment, zero outside the boxes.
    """

    resolution: float = Field(default=0.01, gt=0.0, le=MAX_RESOLUTION, description="Cell size, metres.")
    x_min: float | None = None
    x_max: float | None = None
    y_min: float | None = None
    y_max: float | None = None


class SamplesRequest(CostmapRequest):
    """``POST /api/samples``."""

    n: int = Field(default=10, ge=0, le=MAX_SAMPLES, description="Number of poses.")
    seed: int | None = Field(default=0, ge=0, lt=2**63, description="The same seed gives the same poses.")


class OrientationModel(BaseModel):
    """A component's yaw model: circular mean (rad) and wrapped-normal variance (rad^2)."""

    mean: float
    variance: float


class Box(BaseModel):
    """The axis-aligned box around a component's 3-sigma ellipse."""

    bottom_left: list[float] = Field(min_length=2, max_length=2)
    width: float
    height: float


class AnswerComponent(BaseModel):
    """One returned mixture component."""

    index: int = Field(description="The component's index in the type's mixture.")
    mean: list[float] = Field(min_length=2, max_length=2)
    covariance: list[list[float]]
    weight: float = Field(description="Renormalised over the returned components.")
    box: Box
    orientation: OrientationModel


class AnswerRelation(BaseModel):
    """A relation the algorithm followed."""

    base_type: str
    base_component: int
    target_type: str
    target_component: int


class IgnoredObject(BaseModel):
    """A placed object that played no part in the answer, and why."""

    object_type: str
    x: float
    y: float
    reason: str


class DroppedComponent(BaseModel):
    """A component the algorithm chose but left out, because its whole 3-sigma core is blocked, and why."""

    index: int
    reason: str


class CostmapAnswer(BaseModel):
    """``POST /api/costmap``: the answer of ``Placements.costmap(...).to_dict()``, with ``requested_type``.

    Its JSON Schema is ``costmap_answer`` of ``docs/query.schema.json``. Fields the core adds later are
    passed through (``extra="allow"``), so the answer always equals ``to_dict()``.
    """

    model_config = ConfigDict(extra="allow")

    requested_type: str = Field(description="The object type exactly as requested.")
    object_type: str = Field(description="The VR type the request was resolved to.")
    group: GroupNames
    step: Literal["storage", "all", "cut", "relational", "fallback"]
    components: list[AnswerComponent]
    relations: list[AnswerRelation]
    ignored: list[IgnoredObject]
    model_version: int = Field(description="Version of the model that answered (0: a model file without one).")
    dropped: list[DroppedComponent] = Field(
        default_factory=list, description="Components left out because a placed object or the table edge blocks them."
    )


class RasterAnswer(BaseModel):
    """``POST /api/raster``. ``values[row * columns + col]``: rows run along +y, columns along +x (README)."""

    resolution: float
    bottom_left: list[float] = Field(min_length=2, max_length=2)
    rows: int
    columns: int
    values: list[float] = Field(description="Row-major, in [0, 1], scaled so the maximum is 1.")
    orientations: list[OrientationModel]
    object_type: str
    step: str
    weights: list[float] = Field(description="The returned components' weights, in the order of orientations.")


class SampledPose(BaseModel):
    """A sampled pose and the mixture index of the component it was drawn from."""

    x: float
    y: float
    yaw: float
    component: int


class SamplesAnswer(BaseModel):
    """``POST /api/samples``."""

    samples: list[SampledPose]


class DemoStep(BaseModel):
    """One object placed by the demo."""

    object_type: str
    x: float
    y: float
    yaw: float
    step: str = Field(description="The step of the costmap algorithm that answered.")
    candidates: list[int] = Field(description="The components the answer returned.")
    component: int = Field(description="The component the pose was drawn from.")


class DemoStop(BaseModel):
    """Why one object type stopped."""

    object_type: str
    placed: int
    reason: str
    detail: str


class DemoAnswer(BaseModel):
    """``GET /api/demo``: a breakfast table set one object at a time."""

    group: GroupNames
    steps: list[DemoStep]
    stopped: list[DemoStop]
    complete: bool


class DemonstrationsRequest(_Body):
    """``POST /api/demonstrations``: rows with the CSV's field names as keys, all added or none."""

    rows: list[dict[str, str | float]] = Field(
        min_length=1,
        max_length=MAX_ROWS,
        description="One object per row: the CSV's column names as keys, the fields as strings (numbers are taken "
        "as their decimal text).",
    )
    episode: str | None = Field(default=None, max_length=MAX_NAME_CHARS)


class DemonstrationsAnswer(BaseModel):
    """``POST /api/demonstrations``: returned once the rows are committed."""

    added: int
    revision: int


ModelAnswer.model_rebuild()
