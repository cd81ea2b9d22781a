"""Saving and loading fitted models: identical parameters and answers; every damaged file is refused."""

from __future__ import annotations

import copy
import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.config import Config, TableConfig
from costmap_learning.errors import CostmapLearningError, ModelFileError
from costmap_learning.model.persistence import (
    FORMAT,
    decode_array,
    encode_array,
    fitted_tables,
    load_model,
    model_from_dict,
    model_to_dict,
    read_model,
    save_model,
)
from costmap_learning.model.records import SCHEMA_VERSION, PlacementModel
from costmap_learning.query import Placements


def read_document(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """A model file as (header, payload), the two JSON lines of a single-payload file.

    An indexed file's index line gets its group lines back as ``groups``, and its header loses ``layout``:
    what :func:`write_document` writes from them is the same model as a single-payload file.
    """
    head, _, body = path.read_bytes().partition(b"\n")
    header = json.loads(head)
    if header.pop("layout", None) != "indexed":
        return header, json.loads(body)
    index_line, *group_lines = body.rstrip(b"\n").split(b"\n")
    index = json.loads(index_line)
    return header, {**{k: v for k, v in index.items() if k != "groups"}, "groups": [json.loads(g) for g in group_lines]}


def write_document(path: Path, header: dict[str, Any], payload: Any, *, rehash: bool = True) -> None:
    """Write a model file; with ``rehash`` its checksum is the payload line's sha256, as save_model does."""
    body = json.dumps(payload, separators=(",", ":")).encode()
    if rehash:
        header = {**header, "sha256": hashlib.sha256(body).hexdigest()}
    path.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")


def valid_header() -> dict[str, Any]:
    return {"format": FORMAT, "schema_version": SCHEMA_VERSION, "package_version": "0", "sha256": ""}


@pytest.fixture(params=["real", "bundled"])
def model(request: pytest.FixtureRequest) -> PlacementModel:
    """The real model (skipped without the real data) and the bundled one."""
    return request.getfixturevalue(f"{request.param}_model")


@pytest.fixture
def saved(bundled_model: PlacementModel, tmp_path: Path) -> Path:
    """The bundled model saved to a file."""
    return save_model(bundled_model, tmp_path / "model.json")


def all_answers(placements: Placements) -> list[Any]:
    """Every symbolic location and costmap of every item, with nothing placed and with one object placed."""
    out: list[Any] = []
    for key, group in placements.model.groups.items():
        names = {"kitchen": key[0], "human": key[1], "table": key[2], "context": key[3]}
        types = list(group.items)
        for i, otype in enumerate(types):
            out.append(placements.symbolic_location(otype, storage=True, **names))
            out.append(placements.symbolic_location(otype, storage=False, **names))
            out.append(placements.costmap(otype, **names).to_dict())
            storage = placements.symbolic_location(otype, storage=True, **names)
            out.append(placements.costmap(otype, location=storage, **names).to_dict())
            other = types[(i + 1) % len(types)]
            x, y = group.items[other].destination.means[0]
            out.append(placements.costmap(otype, placed=[(other, x, y)], **names).to_dict())
    return out


# -- round trip -----------------------------------------------------------------------------------------


def test_round_trip_same_model(model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(model, tmp_path / "sub" / "dir" / "model.json")
    assert path == tmp_path / "sub" / "dir" / "model.json"
    loaded = load_model(path)
    assert loaded.same_as(model)
    assert model.same_as(loaded)
    assert loaded.fit_config == model.fit_config
    assert loaded.data_sha256 == model.data_sha256
    assert list(loaded.groups) == list(model.groups)
    for key, group in model.groups.items():
        assert list(loaded.groups[key].items) == list(group.items)
        assert dict(loaded.groups[key].relations) == dict(group.relations)
        for otype, item in group.items.items():
            other = loaded.groups[key].items[otype]
            # bit-identical floats, not merely close
            assert np.array_equal(other.destination.means, item.destination.means)
            assert np.array_equal(other.destination.covariances, item.destination.covariances)
            assert np.array_equal(other.destination.orientation_means, item.destination.orientation_means)
            assert np.array_equal(other.storage.orientation_variances, item.storage.orientation_variances)
            assert other.destination.labels.dtype == item.destination.labels.dtype


def test_round_trip_same_answers(model: PlacementModel, tmp_path: Path) -> None:
    loaded = load_model(save_model(model, tmp_path / "model.json"))
    before, after = Placements(model), Placements(loaded)
    assert all_answers(after) == all_answers(before)
    key = next(iter(model.groups))
    names = {"kitchen": key[0], "human": key[1], "table": key[2], "context": key[3]}
    otype = next(iter(model.groups[key].items))
    a, b = before.costmap(otype, **names), after.costmap(otype, **names)
    assert np.array_equal(a.raster(0.02).values, b.raster(0.02).values)
    assert np.array_equal(a.sample(50, seed=3), b.sample(50, seed=3))


def test_save_load_save_gives_the_same_payload(model: PlacementModel, tmp_path: Path) -> None:
    first = save_model(model, tmp_path / "a.json")
    second = save_model(load_model(first), tmp_path / "b.json")
    payload_a, payload_b = read_document(first)[1], read_document(second)[1]
    assert payload_a.pop("source") == str(model.source)
    payload_b.pop("source")
    assert payload_a == payload_b


def test_file_is_plain_json_with_schema_and_checksum(saved: Path, bundled_model: PlacementModel) -> None:
    raw = saved.read_bytes()
    assert raw.startswith(b"{")
    header, payload = read_document(saved)
    assert header["format"] == FORMAT
    assert header["schema_version"] == SCHEMA_VERSION
    assert isinstance(header["package_version"], str)
    assert re.fullmatch(r"[0-9a-f]{64}", header["sha256"])
    index_line = raw.split(b"\n")[1]  # the header's sha256 covers the index, which holds each group line's
    assert header["sha256"] == hashlib.sha256(index_line).hexdigest()
    assert payload == json.loads(json.dumps(model_to_dict(bundled_model)))
    assert payload["data_sha256"] == bundled_model.data_sha256


def test_save_leaves_no_temporary_files(saved: Path, bundled_model: PlacementModel) -> None:
    save_model(bundled_model, saved)  # overwrite in place
    assert sorted(p.name for p in saved.parent.iterdir()) == ["model.json"]


def test_model_from_dict_round_trip(bundled_model: PlacementModel) -> None:
    assert model_from_dict(json.loads(json.dumps(model_to_dict(bundled_model)))).same_as(bundled_model)


# -- damaged files ---------------------------------------------------------------------------------------


def test_tampered_mean_is_refused(saved: Path) -> None:
    text = saved.read_text(encoding="utf-8")
    match = re.search(r'"means":\[\[-?\d+\.(\d+)', text)
    assert match is not None
    pos = match.start(1) + 2
    tampered = text[:pos] + ("1" if text[pos] != "1" else "2") + text[pos + 1 :]
    assert tampered != text
    for line in tampered.splitlines():
        json.loads(line)  # still valid JSON
    saved.write_text(tampered, encoding="utf-8")
    with pytest.raises(ModelFileError, match=r"checksum mismatch\); refusing to serve it\. Refit"):
        dict(load_model(saved).groups)  # each group's checksum is checked when the group is first read


def test_changed_payload_without_rehash_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    payload["groups"][0]["items"][0]["destination_location"] = "Floor"
    write_document(saved, header, payload, rehash=False)
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        load_model(saved)


def test_changed_checksum_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    header["sha256"] = "0" * 64
    write_document(saved, header, payload, rehash=False)
    with pytest.raises(ModelFileError, match="checksum"):
        load_model(saved)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.99])
def test_truncated_file_is_refused(saved: Path, fraction: float) -> None:
    raw = saved.read_bytes()
    saved.write_bytes(raw[: int(len(raw) * fraction)])
    with pytest.raises(ModelFileError, match=r"is truncated or was modified"):
        load_model(saved)


@pytest.mark.parametrize("keep", [0, 1, 20])
def test_truncated_header_is_refused(saved: Path, keep: int) -> None:
    saved.write_bytes(saved.read_bytes()[:keep])
    with pytest.raises(ModelFileError, match=r"is not a costmap_learning model file"):
        load_model(saved)


def test_binary_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "model.json"
    path.write_bytes(b"\x80\x04\x95\x00\x00\xff\xfe")
    with pytest.raises(ModelFileError, match="not a costmap_learning model file"):
        load_model(path)


def test_missing_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match=r"cannot read model file .*absent\.json"):
        load_model(tmp_path / "absent.json")


@pytest.mark.parametrize("version", [0, SCHEMA_VERSION + 1, str(SCHEMA_VERSION), None])
def test_wrong_schema_version_is_refused(saved: Path, version: Any) -> None:
    header, payload = read_document(saved)
    header["schema_version"] = version
    write_document(saved, header, payload)
    with pytest.raises(ModelFileError, match=rf"has schema version {re.escape(repr(version))}, this package reads"):
        load_model(saved)


def test_missing_schema_version_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    del header["schema_version"]
    write_document(saved, header, payload)
    with pytest.raises(ModelFileError, match="schema version None"):
        load_model(saved)


@pytest.mark.parametrize(
    "document",
    [[], [1, 2], "model", 3, None, {}, {"format": "other"}, {"schema_version": 1, "payload": {}}],
)
def test_not_a_model_file(tmp_path: Path, document: Any) -> None:
    path = tmp_path / "other.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    with pytest.raises(ModelFileError, match="is not a costmap_learning model file"):
        load_model(path)


def test_csv_is_not_a_model_file(tmp_path: Path) -> None:
    path = tmp_path / "demos.csv"
    path.write_text("kitchen_name,human_name\nKITCHEN,THOMAS\n", encoding="utf-8")
    with pytest.raises(ModelFileError, match="is not a costmap_learning model file"):
        load_model(path)


@pytest.mark.parametrize("payload", [None, [], "x", 3])
def test_payload_not_an_object(tmp_path: Path, payload: Any) -> None:
    path = tmp_path / "empty.json"
    write_document(path, valid_header(), payload)
    with pytest.raises(ModelFileError, match="has no payload object"):
        load_model(path)


def test_payload_not_json(tmp_path: Path) -> None:
    path = tmp_path / "model.json"
    body = b"{not json"
    header = {**valid_header(), "sha256": hashlib.sha256(body).hexdigest()}
    path.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")
    with pytest.raises(ModelFileError, match="payload is not valid JSON"):
        load_model(path)


def test_deeply_nested_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    path.write_bytes(b"[" * 100_000)
    with pytest.raises(ModelFileError, match="is not a costmap_learning model file"):
        load_model(path)


def test_deeply_nested_payload_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "deep.json"
    body = b"[" * 100_000 + b"]" * 100_000
    header = {**valid_header(), "sha256": hashlib.sha256(body).hexdigest()}
    path.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")
    with pytest.raises(ModelFileError, match="payload is not valid JSON"):
        load_model(path)


def test_nan_in_payload_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    body = json.dumps(payload, separators=(",", ":")).encode()  # as a single-payload file
    body = re.sub(rb'"means":\[\[-?\d+\.\d+', b'"means":[[NaN', body, count=1).rstrip(b"\n")
    header["sha256"] = hashlib.sha256(body).hexdigest()
    saved.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")
    with pytest.raises(ModelFileError, match=r"\.means: expected finite numbers"):
        load_model(saved)


def _first_item(payload: dict[str, Any]) -> dict[str, Any]:
    return payload["groups"][0]["items"][0]


def _break_means_shape(p: dict[str, Any]) -> None:
    d = _first_item(p)["destination"]
    d["means"] = [[*m, 0.0] for m in d["means"]]


def _ragged_means(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["means"] = [[1.0], [1.0, 2.0]]


def _break_covariance_shape(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["covariances"].pop()


def _break_covariance_definiteness(p: dict[str, Any]) -> None:
    _first_item(p)["storage"]["covariances"][0] = [[1.0, 0.0], [0.0, -1.0]]


def _break_weights(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["weights"][0] += 0.5


def _break_labels(p: dict[str, Any]) -> None:
    d = _first_item(p)["destination"]
    labels = decode_array(d["labels"], "labels").copy()
    labels[0] = len(d["weights"])
    d["labels"] = encode_array(labels)


def _break_yaws_length(p: dict[str, Any]) -> None:
    d = _first_item(p)["destination"]
    d["yaws"] = encode_array(np.append(decode_array(d["yaws"], "yaws"), 0.0))


def _break_points_base64(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["points"]["base64"] = "not base64!"


def _break_points_size(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["points"]["shape"][0] += 1


def _break_points_dtype(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["points"]["dtype"] = "O"


def _break_missing_relation(p: dict[str, Any]) -> None:
    p["groups"][0]["relations"].pop()


def _break_orientation_variance(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["orientation_variances"][0] = -0.5


def _break_empty_mixture(p: dict[str, Any]) -> None:
    d = _first_item(p)["storage"]
    for name in ("means", "covariances", "weights", "orientation_means", "orientation_variances"):
        d[name] = []


def _break_relation_index(p: dict[str, Any]) -> None:
    p["groups"][0]["relations"][0][2][0] = 99


def _break_relation_type(p: dict[str, Any]) -> None:
    relation = p["groups"][0]["relations"][0]
    relation[1] = relation[0]


def _break_group_key(p: dict[str, Any]) -> None:
    p["groups"][0]["key"] = ["KITCHEN", "ALICE"]


def _drop_field(p: dict[str, Any]) -> None:
    del _first_item(p)["destination"]["orientation_means"]


def _break_fit_config(p: dict[str, Any]) -> None:
    p["fit_config"]["k_min"] = 0


def _unknown_fit_parameter(p: dict[str, Any]) -> None:
    p["fit_config"]["bandwidth"] = 1


def _groups_not_a_list(p: dict[str, Any]) -> None:
    p["groups"] = 3


def _string_in_means(p: dict[str, Any]) -> None:
    _first_item(p)["destination"]["means"][0][0] = "left"


@pytest.mark.parametrize(
    ("damage", "pattern"),
    [
        (_break_means_shape, r"destination\.means: expected an array of shape \(None, 2\), got \(\d+, 3\)"),
        (_ragged_means, r"malformed model payload \(ValueError"),
        (_break_covariance_shape, r"destination\.covariances: expected an array of shape"),
        (_break_covariance_definiteness, r"storage\.covariances: expected positive definite"),
        (_break_weights, r"destination\.weights: expected non-negative weights summing to 1"),
        (_break_missing_relation, r"every ordered pair of object types needs a relation; missing"),
        (_break_orientation_variance, r"destination\.orientation_variances: expected positive variances"),
        (_break_labels, r"destination\.labels: expected component indices"),
        (_break_yaws_length, r"destination\.yaws: expected an array of shape"),
        (_break_points_base64, r"destination\.points: base64 data is corrupt"),
        (_break_points_size, r"destination\.points: \d+ bytes do not fill shape"),
        (_break_points_dtype, r"destination\.points: dtype 'O' is not one of"),
        (_break_empty_mixture, r"storage\.means: expected an array of shape \(None, 2\), got \(0,\)"),
        (_break_relation_index, r"has component indices out of range"),
        (_break_relation_type, r"names an unknown or the same type"),
        (_break_group_key, r"expected \(kitchen, human, table, context\)"),
        (_drop_field, r"malformed model payload \(KeyError: 'orientation_means'\)"),
        (_break_fit_config, r"malformed model payload \(ConfigError: need 1 <= k_min"),
        (_unknown_fit_parameter, r"malformed model payload \(TypeError"),
        (_groups_not_a_list, r"malformed model payload \(TypeError"),
        (_string_in_means, r"malformed model payload \(ValueError"),
    ],
)
def test_consistent_but_malformed_payload(saved: Path, damage: Any, pattern: str) -> None:
    header, payload = read_document(saved)
    damage(payload)
    write_document(saved, header, payload)
    with pytest.raises(ModelFileError, match=pattern) as info:
        load_model(saved)
    assert str(saved) in str(info.value)


def _nan_mean(c: dict[str, Any]) -> None:
    c["means"][0][0] = float("nan")


def _infinite_yaw(c: dict[str, Any]) -> None:
    yaws = decode_array(c["yaws"], "yaws").copy()
    yaws[-1] = np.inf
    c["yaws"] = encode_array(yaws)


def _indefinite_covariance(c: dict[str, Any]) -> None:
    c["covariances"][-1] = [[1.0, 2.0], [2.0, 1.0]]


def _weights_over_one(c: dict[str, Any]) -> None:
    c["weights"][-1] += 1e-3


def _negative_weight(c: dict[str, Any]) -> None:
    w = c["weights"]
    w[0], w[-1] = -w[0], w[-1] + 2 * w[0]  # still sums to 1


def _zero_yaw_variance(c: dict[str, Any]) -> None:
    c["orientation_variances"][-1] = 0.0


def _label_too_large(c: dict[str, Any]) -> None:
    labels = decode_array(c["labels"], "labels").copy()
    labels[-1] = len(c["weights"])
    c["labels"] = encode_array(labels)


def _negative_label(c: dict[str, Any]) -> None:
    labels = decode_array(c["labels"], "labels").copy()
    labels[0] = -1
    c["labels"] = encode_array(labels)


@pytest.mark.parametrize(
    ("damage", "field"),
    [
        (_nan_mean, r"means: expected finite numbers"),
        (_infinite_yaw, r"yaws: expected finite numbers"),
        (_indefinite_covariance, r"covariances: expected positive definite"),
        (_weights_over_one, r"weights: expected non-negative weights summing to 1"),
        (_negative_weight, r"weights: expected non-negative weights summing to 1"),
        (_zero_yaw_variance, r"orientation_variances: expected positive variances"),
        (_label_too_large, r"labels: expected component indices"),
        (_negative_label, r"labels: expected component indices"),
    ],
)
@pytest.mark.parametrize("where", ["first", "middle", "last"])
def test_a_bad_value_in_any_costmap_of_a_group_is_refused_naming_that_costmap(
    saved: Path, damage: Any, field: str, where: str
) -> None:
    """A group's costmaps are checked together; a fault in any one of them is found and named."""
    header, payload = read_document(saved)
    group = payload["groups"][-1]
    slots = [(item["object_type"], kind) for item in group["items"] for kind in ("storage", "destination")]
    otype, kind = slots[{"first": 0, "middle": len(slots) // 2, "last": -1}[where]]
    costmap = next(item for item in group["items"] if item["object_type"] == otype)[kind]
    damage(costmap)
    write_document(saved, header, payload)
    name = re.escape(f"{'/'.join(group['key'])}/{otype}.{kind}.")
    with pytest.raises(ModelFileError, match=name + field):
        load_model(saved)


# -- arbitrary damage, only our error -------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=8,
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths to every node of a JSON tree, truncating long lists to their first two entries."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node[:2]):
            out += _paths(v, (*prefix, i))
    return out


@pytest.fixture(scope="module")
def small_payload() -> dict[str, Any]:
    """A saved model's payload with one group of two items, so damage is cheap to check."""
    from costmap_learning.config import FitConfig
    from costmap_learning.demonstrations import load_demonstrations
    from costmap_learning.model.fitting import fit_model

    demos, _ = load_demonstrations(None)
    mask = (demos.human == demos.human[0]) & (demos.context == demos.context[0])
    mask &= np.isin(demos.object_type, ["BowlLarge", "SpoonSoup"])
    model = fit_model(demos.select(mask), FitConfig(n_jobs=1), data_sha256="0" * 64, source="test")
    return json.loads(json.dumps(model_to_dict(model)))


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    database=None,
)
@given(data=st.data())
def test_arbitrary_damage_gives_only_model_file_error(
    small_payload: dict[str, Any], tmp_path: Path, data: st.DataObject
) -> None:
    payload = copy.deepcopy(small_payload)
    paths = _paths(payload)
    path = data.draw(st.sampled_from(paths[1:]))
    value = data.draw(JSON_VALUES)
    node = payload
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value
    file = tmp_path / "damaged.json"
    write_document(file, valid_header(), payload)
    try:
        load_model(file)
    except CostmapLearningError as exc:
        assert isinstance(exc, ModelFileError)


def _int_paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to an int (not a bool) in a JSON document."""
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in _int_paths(v, (*path, k))]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in _int_paths(v, (*path, i))]
    return [path] if isinstance(node, int) and not isinstance(node, bool) else []


def test_an_int_too_large_for_int64_anywhere_is_a_model_file_error(
    small_payload: dict[str, Any], tmp_path: Path
) -> None:
    # The fuzz test above once drew 2**70 for a seat count: numpy raised OverflowError past the file checks.
    paths = _int_paths(small_payload)
    assert any("seat_counts" in p for p in paths), "the payload has seats (place_settings is the default)"
    for path in paths:
        payload = copy.deepcopy(small_payload)
        node = payload
        for step in path[:-1]:
            node = node[step]
        node[path[-1]] = 2**70
        file = tmp_path / "damaged.json"
        write_document(file, valid_header(), payload)
        try:
            load_model(file)
        except CostmapLearningError as exc:
            assert isinstance(exc, ModelFileError), path


# -- empty models and groups ------------------------------------------------------------------------------------


def test_empty_model_with_a_valid_checksum_is_refused(saved: Path) -> None:
    # Issue 9: such a file loaded, the node logged "ready", then refused every request with "choose one of []".
    header, payload = read_document(saved)
    payload["groups"] = []
    write_document(saved, header, payload)
    with pytest.raises(ModelFileError, match=r"the model has no groups: it can answer no query") as info:
        load_model(saved)
    assert str(saved) in str(info.value)


def test_group_without_object_types_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    payload["groups"][1]["items"] = []
    payload["groups"][1]["relations"] = []
    write_document(saved, header, payload)
    key = "/".join(payload["groups"][1]["key"])
    with pytest.raises(ModelFileError, match=rf"group {re.escape(key)} has no object types"):
        load_model(saved)


def test_repeated_group_is_refused(saved: Path) -> None:
    header, payload = read_document(saved)
    payload["groups"].append(copy.deepcopy(payload["groups"][0]))
    write_document(saved, header, payload)
    with pytest.raises(ModelFileError, match="appears more than once"):
        load_model(saved)


def test_empty_model_cannot_be_built(bundled_model: PlacementModel) -> None:
    import dataclasses

    from costmap_learning.errors import EmptyModelError

    with pytest.raises(EmptyModelError, match="needs at least one group"):
        dataclasses.replace(bundled_model, groups={})
    group = next(iter(bundled_model.groups.values()))
    with pytest.raises(EmptyModelError, match=r"group KITCHEN/.* has no object type"):
        dataclasses.replace(group, items={}, relations={})
    assert issubclass(EmptyModelError, CostmapLearningError)


def test_load_summary_is_kept_in_the_header(bundled_model: PlacementModel, tmp_path: Path) -> None:
    from costmap_learning.model.persistence import read_model

    path = save_model(bundled_model, tmp_path / "m.json", load_summary="kept 3 of 4 rows, dropped 1")
    model, info = read_model(path)
    assert info.load_summary == "kept 3 of 4 rows, dropped 1"
    assert model.same_as(bundled_model)
    assert read_model(save_model(bundled_model, tmp_path / "n.json"))[1].load_summary is None


def test_saving_to_a_fifo_writes_through_it_and_leaves_it_a_fifo(tmp_path: Path) -> None:
    """``fit -o /dev/null`` as root must not put a regular file in /dev/null's place (tested on a FIFO)."""
    import os
    import stat
    import threading

    from costmap_learning.model.cache import load_or_fit

    model, _ = load_or_fit(None, cache_dir=tmp_path / "cache")
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    received: list[bytes] = []
    reader = threading.Thread(target=lambda: received.append(fifo.read_bytes()), daemon=True)
    reader.start()
    save_model(model, fifo)
    reader.join(30)
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    assert received and received[0].startswith(b"{")


# -- the tables a model was learned in the frames of (schema 3) ------------------------------------------------

TURNED = TableConfig("rectangular_table", 2.5, -1.0, 0.805, 2.455, yaw=2.1)


def _rewrite_index(path: Path, change: Any) -> None:
    """Change an indexed file's index line with ``change`` (index dict -> None) and recompute its checksum."""
    head, index_line, rest = path.read_bytes().split(b"\n", 2)
    header, index = json.loads(head), json.loads(index_line)
    change(index)
    index_line = json.dumps(index, separators=(",", ":")).encode()
    header["sha256"] = hashlib.sha256(index_line).hexdigest()
    path.write_bytes(json.dumps(header).encode() + b"\n" + index_line + b"\n" + rest)


def test_a_model_file_records_the_tables_it_was_learned_in_the_frames_of(
    bundled_model: PlacementModel, tmp_path: Path
) -> None:
    other = TableConfig("round_table", -1.0, 0.5, 1.2, 1.2)
    path = save_model(bundled_model, tmp_path / "model.json", tables=(TURNED, other))
    model, info = read_model(path)
    assert info.tables == (TURNED, other)  # by name
    assert model.same_as(bundled_model)
    head, index_line, _ = path.read_bytes().split(b"\n", 2)
    assert json.loads(head)["schema_version"] == SCHEMA_VERSION == 3
    # Plain JSON in the index, which the header's checksum (and a signature) covers.
    assert json.loads(index_line)["tables"][0] == {
        "name": "rectangular_table",
        "x": 2.5,
        "y": -1.0,
        "yaw": 2.1,
        "length": 0.805,
        "width": 2.455,
    }
    # Without tables nothing is recorded.
    plain = save_model(bundled_model, tmp_path / "plain.json")
    assert "tables" not in json.loads(plain.read_bytes().split(b"\n")[1])
    assert read_model(plain)[1].tables == ()


def test_only_the_tables_a_group_is_at_are_recorded(bundled_model: PlacementModel) -> None:
    elsewhere = TableConfig("round_table", -1.0, 0.5, 1.2, 1.2)
    assert fitted_tables(bundled_model, (elsewhere, TURNED)) == (TURNED,)


@pytest.mark.parametrize("version", [1, 2])
def test_files_of_schemas_1_and_2_load_without_tables(
    version: int, bundled_model: PlacementModel, tmp_path: Path
) -> None:
    path = save_model(bundled_model, tmp_path / "model.json")
    if version == 1:  # the single-payload layout
        header, payload = read_document(path)
        write_document(path, {**header, "schema_version": 1}, payload)
    else:
        head, rest = path.read_bytes().split(b"\n", 1)
        path.write_bytes(json.dumps({**json.loads(head), "schema_version": 2}).encode() + b"\n" + rest)
    model, info = read_model(path)
    assert info.tables == () and model.same_as(bundled_model)


@pytest.mark.parametrize(
    ("tables", "pattern"),
    [
        ({"name": "t"}, r"tables: expected a list of tables, got dict"),
        ([{"name": "t", "x": 0.0}], r"tables\[0\]: expected an object with the keys \['name', 'x', 'y', 'yaw'"),
        (
            [{"name": "t", "x": 0.0, "y": 0.0, "yaw": 0.0, "length": -1.0, "width": 1.0}],
            r"tables\[0\]: table 't': length must be a number of metres in \(0, 100\], got -1",
        ),
        (
            [{"name": "t", "x": "far", "y": 0.0, "yaw": 0.0, "length": 1.0, "width": 1.0}],
            r"tables\[0\]: table 't': x must be a finite number, got 'far'",
        ),
        (
            [{"name": "t", "x": 0.0, "y": 0.0, "yaw": 0.0, "length": 1.0, "width": 1.0}] * 2,
            r"tables: \['t'\] recorded more than once",
        ),
    ],
)
def test_malformed_recorded_tables_are_refused_naming_the_entry(
    tables: Any, pattern: str, bundled_model: PlacementModel, tmp_path: Path
) -> None:
    path = save_model(bundled_model, tmp_path / "model.json", tables=(TURNED,))
    _rewrite_index(path, lambda index: index.__setitem__("tables", tables))
    with pytest.raises(ModelFileError, match=rf"model file .*model.json: {pattern}"):
        read_model(path)


def test_the_recorded_tables_are_covered_by_the_checksum(bundled_model: PlacementModel, tmp_path: Path) -> None:
    path = save_model(bundled_model, tmp_path / "model.json", tables=(TURNED,))
    path.write_bytes(path.read_bytes().replace(b'"yaw":2.1', b'"yaw":2.2'))
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        read_model(path)


def test_the_config_wins_over_a_recorded_table_and_says_so(caplog: pytest.LogCaptureFixture) -> None:
    other = TableConfig("round_table", -1.0, 0.5, 1.2, 1.2)
    at_home = TableConfig("rectangular_table", -0.9175, 1.7925, 0.805, 2.455)
    config = Config(tables=(at_home,))
    with caplog.at_level("WARNING", logger="costmap_learning.config"):
        merged = config.with_recorded_tables((TURNED, other), "model file m.json")
    assert merged.tables == (at_home, other)  # the config's own, then the recorded one it did not name
    assert [r.getMessage() for r in caplog.records] == [
        "table rectangular_table: the config's [tables.rectangular_table] (x=-0.9175 y=1.7925 yaw=0, 0.805 x 2.455 "
        "m) differs from the one model file m.json was fitted with (x=2.5 y=-1 yaw=2.1, 0.805 x 2.455 m); using "
        "the config's"
    ]
    caplog.clear()
    with caplog.at_level("WARNING", logger="costmap_learning.config"):
        assert Config(tables=(TURNED,)).with_recorded_tables((TURNED,)).tables == (TURNED,)
        assert Config().with_recorded_tables(()) == Config()
    assert caplog.records == []
