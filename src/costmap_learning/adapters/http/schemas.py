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
    "MAX_RESOLUTION",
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
    "EvaluationReport",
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

_NAME_TEXT = (
    "{level} name; may be left out where the model has only one (an unknown name is a 404 listing the known ones)."
)
_M = "metres in the frame of the demonstrations"
_YAW = Field(ge=-3.141592653589794, le=3.141592653589794, description="Yaw, rad, in (-pi, pi].")


def _name(level: str) -> str:
    return _NAME_TEXT.format(level=level)


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Answer(BaseModel):
    """A response body whose fields are exactly the documented ones (an extra field fails loudly)."""

    model_config = ConfigDict(extra="forbid")


class Error(BaseModel):
    """Every error answer: the package's message (or the field that failed validation, and why)."""

    detail: str = Field(description="What was expected, what arrived and what to do.")


class Health(BaseModel):
    """``GET /api/health``."""

    status: Literal["ok"] = Field(description="Always 'ok' when the server answers.")
    model_version: int = Field(ge=0, description="Version of the served model; increases with every refit.")
    groups: int = Field(ge=0, description="Number of (kitchen, human, table, context) groups of the served model.")


class TableInfo(BaseModel):
    """The destination table's rectangle in the map frame, metres (config ``[table]``)."""

    name: str = Field(description="The table's name (the `table` level of the groups).")
    x_min: float = Field(description=f"Smallest x of the table top, {_M}.")
    x_max: float = Field(description=f"Largest x of the table top, {_M}.")
    y_min: float = Field(description=f"Smallest y of the table top, {_M}.")
    y_max: float = Field(description=f"Largest y of the table top, {_M}.")


class ItemInfo(BaseModel):
    """One learned object type of a group."""

    object_type: str = Field(description="VR type, e.g. SpoonSoup.")
    n_samples: int = Field(ge=0, description="Training rows of the type in the group.")


class GroupInfo(BaseModel):
    """One (kitchen, human, table, context) group and its learned object types."""

    kitchen: str = Field(description="The group's kitchen.")
    human: str = Field(description="The person who demonstrated.")
    table: str = Field(description="The destination table.")
    context: str = Field(description="The occasion, e.g. BREAKFAST.")
    items: list[ItemInfo] = Field(description="The object types learned for the group.")


class GroupsAnswer(BaseModel):
    """``GET /api/groups``."""

    groups: list[GroupInfo] = Field(description="Every group of the served model.")
    methods: list[str] = Field(description="Fitting methods the server can answer with (query parameter `method`).")
    table: TableInfo = Field(description="The destination table's rectangle.")


class ModelComponent(BaseModel):
    """One destination mixture component, with its fitted (not renormalised) weight."""

    mean: list[float] = Field(min_length=2, max_length=2, description=f"(x, y), {_M}.")
    covariance: list[list[float]] = Field(
        min_length=2, max_length=2, description="2x2 row-major covariance of (x, y), m^2."
    )
    weight: float = Field(ge=0.0, le=1.0, description="The mixture weight as fitted (the type's weights sum to 1).")
    orientation_mean: float = Field(description="Circular mean yaw, rad, in (-pi, pi].")
    orientation_variance: float = Field(ge=0.0, description="Wrapped-normal variance of the yaw, rad^2.")


class ModelItem(BaseModel):
    """What was learned for one object type: its destination mixture."""

    components: list[ModelComponent] = Field(min_length=1, description="The destination mixture's components.")


class FootprintInfo(BaseModel):
    """An object's outline seen from above: a disc (length = width = diameter) or a rectangle, metres."""

    shape: str = Field(description="'disc' or 'rectangle' (length along the object's yaw, width across it).")
    length: float = Field(gt=0.0, description="Along the object's own x axis (its yaw), metres; a disc's diameter.")
    width: float = Field(gt=0.0, description="Across the object's yaw, metres; a disc's diameter.")


class Seat(BaseModel):
    """A learned seat: its origin on the table edge and the yaw of its forward axis (into the table)."""

    name: str = Field(description="A label: the table side and the seat's index.")
    x: float = Field(description=f"The seat frame's origin on the table edge, x, {_M}.")
    y: float = Field(description=f"The seat frame's origin on the table edge, y, {_M}.")
    facing: float = Field(description="Yaw of the seat frame's +x axis, rad.")
    side: str = Field(description="The table edge the person sits at.")
    n_settings: int = Field(ge=0, description="Place settings demonstrated at the seat.")
    weight: float = Field(ge=0.0, le=1.0, description="Share of the settings made at the seat.")


class GroupNames(BaseModel):
    """The group that answered: the names as resolved."""

    model_config = ConfigDict(extra="forbid")

    kitchen: str = Field(min_length=1, description="The kitchen, as resolved.")
    human: str = Field(min_length=1, description="The person, as resolved.")
    table: str = Field(min_length=1, description="The table, as resolved.")
    context: str = Field(min_length=1, description="The context, as resolved.")


class ModelAnswer(BaseModel):
    """``GET /api/model``: one group's learned destinations, the types' footprints, the seats and the table."""

    group: GroupNames = Field(description="The group, names as resolved.")
    method: str = Field(description="The fitting method of the model that answered.")
    model_version: int = Field(ge=0, description="Version of the model that answered.")
    items: dict[str, ModelItem] = Field(description="Per VR type, its destination mixture.")
    footprints: dict[str, FootprintInfo] = Field(description="Per VR type; types without a known size are left out.")
    seats: list[Seat] = Field(description="The group's learned seats (place_settings method; empty otherwise).")
    table: TableInfo = Field(description="The destination table's rectangle.")


class _Query(_Body):
    object_type: str = Field(min_length=1, max_length=MAX_NAME_CHARS, description="Planner or VR type, any case.")
    kitchen: str = Field(default="", max_length=MAX_NAME_CHARS, description=_name("Kitchen"))
    human: str = Field(default="", max_length=MAX_NAME_CHARS, description=_name("Human"))
    table: str = Field(default="", max_length=MAX_NAME_CHARS, description=_name("Table"))
    context: str = Field(default="", max_length=MAX_NAME_CHARS, description=_name("Context"))
    method: str | None = Field(
        default=None, max_length=MAX_NAME_CHARS, description="Fitting method (default: the server's)."
    )


class LocationRequest(_Query):
    """``POST /api/location``."""

    storage: bool = Field(default=False, description="true: where it is kept; false: where it goes.")


class LocationAnswer(BaseModel):
    """``POST /api/location``: as ``costmap-learning query location`` prints it."""

    requested_type: str = Field(description="The object type exactly as requested.")
    object_type: str = Field(description="The VR type the request was resolved to.")
    group: GroupNames = Field(description="The group that answered, names as resolved.")
    storage: bool = Field(description="Whether the storage location (true) or the destination was asked for.")
    location: str = Field(description="The symbolic location, e.g. a drawer's or a table's name.")


class Pose(BaseModel):
    """A placed object: its type and position, metres in the data's frame."""

    model_config = ConfigDict(extra="forbid")

    object_type: str = Field(min_length=1, max_length=MAX_NAME_CHARS, description="Planner or VR type, any case.")
    x: float = Field(description=f"Position x, {_M}.")
    y: float = Field(description=f"Position y, {_M}.")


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
    x_min: float | None = Field(default=None, description=f"Window: smallest x, {_M} (all four bounds or none).")
    x_max: float | None = Field(default=None, description=f"Window: largest x, {_M}.")
    y_min: float | None = Field(default=None, description=f"Window: smallest y, {_M}.")
    y_max: float | None = Field(default=None, description=f"Window: largest y, {_M}.")


class SamplesRequest(CostmapRequest):
    """``POST /api/samples``."""

    n: int = Field(default=10, ge=0, le=MAX_SAMPLES, description="Number of poses.")
    seed: int | None = Field(default=0, ge=0, lt=2**63, description="The same seed gives the same poses.")


class OrientationModel(_Answer):
    """A component's yaw model: circular mean (rad) and wrapped-normal variance (rad^2)."""

    mean: float = _YAW
    variance: float = Field(gt=0.0, description="Wrapped-normal variance of the yaw, rad^2.")


class Box(_Answer):
    """The axis-aligned box around a component's 3-sigma ellipse."""

    bottom_left: list[float] = Field(min_length=2, max_length=2, description=f"(x, y) of its corner, {_M}.")
    width: float = Field(gt=0.0, description="Extent along x, metres.")
    height: float = Field(gt=0.0, description="Extent along y, metres.")


class AnswerComponent(_Answer):
    """One returned mixture component."""

    index: int = Field(ge=0, description="The component's index in the type's mixture.")
    mean: list[float] = Field(min_length=2, max_length=2, description=f"(x, y), {_M}.")
    covariance: list[list[float]] = Field(
        min_length=2, max_length=2, description="2x2 row-major covariance of (x, y), m^2; symmetric positive definite."
    )
    weight: float = Field(gt=0.0, le=1.0, description="Renormalised over the returned components.")
    box: Box = Field(description="The axis-aligned box around the component's 3-sigma ellipse.")
    orientation: OrientationModel = Field(description="The component's yaw model.")


class AnswerRelation(_Answer):
    """A relation the algorithm followed: ``base_component`` of ``base_type`` relates to ``target_component``."""

    base_type: str = Field(min_length=1, description="The placed type the relation starts from.")
    base_component: int = Field(ge=0, description="The base type's component the placed object falls into.")
    target_type: str = Field(min_length=1, description="The requested type.")
    target_component: int = Field(ge=0, description="The requested type's component it relates to.")


class IgnoredObject(_Answer):
    """A placed object that played no part in the answer, and why."""

    object_type: str = Field(min_length=1, description="As given in `placed`.")
    x: float = Field(description=f"Position x, {_M}.")
    y: float = Field(description=f"Position y, {_M}.")
    reason: str = Field(min_length=1, description="Why it was ignored (e.g. a type the group does not know).")


class DroppedComponent(_Answer):
    """A component the algorithm chose but left out, because its whole 3-sigma core is blocked, and why."""

    index: int = Field(ge=0, description="Its index in the item's mixture.")
    reason: str = Field(description="What blocks it: a placed object's footprint, or the table's edge.")


class CostmapAnswer(_Answer):
    """``POST /api/costmap``: the answer of ``Placements.costmap(...).to_dict()``, with ``requested_type``.

    Its JSON Schema is ``costmap_answer`` of ``docs/query.schema.json`` without the CLI's ``raster`` and
    ``samples`` (``/api/raster`` and ``/api/samples`` answer those): the same field set, no other
    (``additionalProperties: false`` in both; a field the core adds must be added here and there).
    """

    requested_type: str = Field(min_length=1, description="The object type exactly as requested.")
    object_type: str = Field(min_length=1, description="The VR type the request was resolved to.")
    group: GroupNames = Field(description="The group that answered, names as resolved.")
    step: Literal["storage", "all", "cut", "relational", "fallback"] = Field(
        description="The step of the algorithm that produced the answer (README, 'The costmap algorithm')."
    )
    components: list[AnswerComponent] = Field(min_length=1, description="The returned components, by index.")
    relations: list[AnswerRelation] = Field(description="The relations followed (relational and fallback steps).")
    ignored: list[IgnoredObject] = Field(description="Placed objects that played no part, and why.")
    model_version: int = Field(ge=0, description="Version of the model that answered (0: a model file without one).")
    dropped: list[DroppedComponent] = Field(
        default_factory=list, description="Components left out because a placed object or the table edge blocks them."
    )


class RasterAnswer(BaseModel):
    """``POST /api/raster``. ``values[row * columns + col]``: rows run along +y, columns along +x (README)."""

    resolution: float = Field(gt=0.0, description="Cell size, metres.")
    bottom_left: list[float] = Field(min_length=2, max_length=2, description=f"Corner of the first cell, {_M}.")
    rows: int = Field(ge=1, description="Cells along +y.")
    columns: int = Field(ge=1, description="Cells along +x.")
    values: list[float] = Field(description="Row-major, in [0, 1], scaled so the maximum is 1.")
    orientations: list[OrientationModel] = Field(description="The returned components' yaw models.")
    object_type: str = Field(description="The VR type the request was resolved to.")
    step: str = Field(description="The step of the algorithm that produced the answer.")
    weights: list[float] = Field(description="The returned components' weights, in the order of orientations.")


class SampledPose(BaseModel):
    """A sampled pose and the mixture index of the component it was drawn from."""

    x: float = Field(description=f"Position x, {_M}.")
    y: float = Field(description=f"Position y, {_M}.")
    yaw: float = Field(description="Yaw, rad, in (-pi, pi].")
    component: int = Field(ge=0, description="Mixture index of the component it was drawn from.")


class SamplesAnswer(BaseModel):
    """``POST /api/samples``."""

    samples: list[SampledPose] = Field(description="The drawn poses; free of placed objects' footprints.")


class DemoStep(BaseModel):
    """One object placed by the demo."""

    object_type: str = Field(description="The VR type placed.")
    x: float = Field(description=f"Position x, {_M}.")
    y: float = Field(description=f"Position y, {_M}.")
    yaw: float = Field(description="Yaw, rad.")
    step: str = Field(description="The step of the costmap algorithm that answered.")
    candidates: list[int] = Field(description="The components the answer returned.")
    component: int = Field(description="The component the pose was drawn from.")


class DemoStop(BaseModel):
    """Why one object type stopped."""

    object_type: str = Field(description="The VR type.")
    placed: int = Field(ge=0, description="How many of it were placed.")
    reason: str = Field(description="Why it stopped (every place taken, a shared item placed once, ...).")
    detail: str = Field(description="The reason in words.")


class DemoAnswer(BaseModel):
    """``GET /api/demo``: a breakfast table set one object at a time."""

    group: GroupNames = Field(description="The group, names as resolved.")
    steps: list[DemoStep] = Field(description="The objects in the order they were placed.")
    stopped: list[DemoStop] = Field(description="Why each object type stopped.")
    complete: bool = Field(description="Whether every type stopped because its places were all taken.")


class DemonstrationsRequest(_Body):
    """``POST /api/demonstrations``: rows with the CSV's field names as keys, all added or none."""

    rows: list[dict[str, str | float]] = Field(
        min_length=1,
        max_length=MAX_ROWS,
        description="One object per row: the CSV's column names as keys, the fields as strings (numbers are taken "
        "as their decimal text).",
    )
    episode: str | None = Field(
        default=None, max_length=MAX_NAME_CHARS, description="The episode the rows belong to (one table setting)."
    )


class DemonstrationsAnswer(BaseModel):
    """``POST /api/demonstrations``: returned once the rows are committed."""

    added: int = Field(ge=0, description="Rows added.")
    revision: int = Field(ge=0, description="The store's revision after the commit.")


# -- GET /api/evaluate: mirrors costmap_learning.evaluation.EvaluationReport.to_dict(per_type=True) ------------


class LogLikelihoodSummary(BaseModel):
    """Held-out log-likelihoods: their count, mean, median and worst (None where there are none)."""

    n: int = Field(ge=0, description="Scored demonstrations.")
    mean: float | None = Field(description="Mean, natural log.")
    median: float | None = Field(description="Median, natural log.")
    worst: float | None = Field(description="The lowest, natural log.")


class NextObjectSummary(BaseModel):
    """Next-object errors: distance from the demonstrated position to the answer's highest-weight mean."""

    n: int = Field(ge=0, description="Queries asked.")
    unanswered: int = Field(ge=0, description="Queries answered with 'no free placement' (infinitely far).")
    median_m: float | None = Field(description="Median error, metres.")
    p90_m: float | None = Field(description="90th percentile error, metres.")
    within: dict[str, float | None] = Field(description="Share of errors within each radius (metres, as text).")


class TypeScores(BaseModel):
    """The metrics of one object type."""

    symmetric: bool = Field(description="Whether the catalogue declares the type rotationally symmetric.")
    log_likelihood: LogLikelihoodSummary = Field(description="Held-out position log-likelihood, ln(1/m^2).")
    coverage: float | None = Field(description="Share within Mahalanobis distance 3 of a component.")
    yaw_log_likelihood: LogLikelihoodSummary = Field(description="Held-out yaw log-likelihood, ln(1/rad).")
    next_object: NextObjectSummary = Field(description="Next-object errors.")


class KMiss(BaseModel):
    """A (group, type) whose fitted component count is not the generator's truth."""

    group: list[str] = Field(min_length=4, max_length=4, description="(kitchen, human, table, context).")
    object_type: str = Field(description="The VR type.")
    fitted: int = Field(description="The fitted component count.")
    true: int = Field(description="The true component count.")


class MethodScores(BaseModel):
    """Every metric of one fitting method."""

    method: str = Field(description="The fitting method.")
    log_likelihood: LogLikelihoodSummary = Field(description="Held-out position log-likelihood, ln(1/m^2).")
    coverage: float | None = Field(description="Share within Mahalanobis distance 3 of at least one component.")
    yaw_log_likelihood: LogLikelihoodSummary = Field(description="Yaw log-likelihood, the non-symmetric types.")
    yaw_log_likelihood_symmetric: LogLikelihoodSummary = Field(description="The same, the symmetric types.")
    next_object: NextObjectSummary = Field(description="Next-object errors.")
    k_recovery: float | None = Field(description="Share of (group, type) with the true k; None without truth.")
    k_misses: list[KMiss] = Field(description="The (group, type) pairs whose k was wrong.")
    unscored: int = Field(ge=0, description="Held-out rows whose type the fold's model left out.")
    per_type: dict[str, TypeScores] = Field(default_factory=dict, description="The metrics per object type.")


class EvaluationReport(BaseModel):
    """``GET /api/evaluate``: ``EvaluationReport.to_dict(per_type=True)`` of the served demonstrations."""

    source: str = Field(description="Where the demonstrations came from (a CSV path, a store URL).")
    n_rows: int = Field(ge=0, description="Demonstration rows.")
    folds: int = Field(ge=2, description="K of the K-fold split.")
    held_out: int = Field(ge=0, description="Rows held out once.")
    next_object_protocol: str = Field(description="'episode', or 'nearby' (the stand-in, which flatters).")
    nearby_radius_m: float = Field(description="The stand-in's radius, metres.")
    notes: list[str] = Field(description="The protocol in words.")
    methods: list[MethodScores] = Field(description="One per evaluated method, in the order asked.")


ModelAnswer.model_rebuild()
