"""Authenticity of model files: HMAC-SHA256 with a configured key; what the sha256 alone does not protect."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import pytest

from costmap_learning.errors import ConfigError, ModelFileError
from costmap_learning.model.cache import load_or_fit
from costmap_learning.model.persistence import load_model, read_model, save_model
from costmap_learning.model.records import PlacementModel
from costmap_learning.model.signing import (
    ENV_KEY,
    ENV_KEY_FILE,
    MIN_KEY_BYTES,
    key_from_environment,
    read_key_file,
    resolve_key,
    sign,
    verify,
)

KEY = b"correct horse battery staple"
OTHER = b"another key of enough length"
LOGGER = "costmap_learning.model.persistence"


def split(path: Path) -> tuple[dict[str, Any], bytes]:
    head, _, body = path.read_bytes().partition(b"\n")
    return json.loads(head), body.rstrip(b"\n")


def edit_payload_and_rehash(path: Path) -> None:
    """What someone editing a model file by hand does: change a parameter and recompute the sha256s.

    In an indexed file: the first group's line, its sha256 and length in the index, and the index's sha256.
    """
    header, body = split(path)
    index_line, *group_lines = body.split(b"\n")
    index = json.loads(index_line)
    group = json.loads(group_lines[0])
    group["items"][0]["destination_location"] = "Floor"
    group_lines[0] = json.dumps(group, separators=(",", ":")).encode()
    offset = 0
    for entry, line in zip(index["groups"], group_lines, strict=True):
        entry.update(offset=offset, length=len(line), sha256=hashlib.sha256(line).hexdigest())
        offset += len(line) + 1
    index_line = json.dumps(index, separators=(",", ":")).encode()
    header["sha256"] = hashlib.sha256(index_line).hexdigest()
    path.write_bytes(json.dumps(header).encode() + b"\n" + b"\n".join([index_line, *group_lines]) + b"\n")


@pytest.fixture
def signed(bundled_model: PlacementModel, tmp_path: Path) -> Path:
    return save_model(bundled_model, tmp_path / "signed.model.json", key=KEY)


@pytest.fixture
def unsigned(bundled_model: PlacementModel, tmp_path: Path) -> Path:
    return save_model(bundled_model, tmp_path / "unsigned.model.json", key=None)


def test_signed_file_loads_with_its_key(signed: Path, bundled_model: PlacementModel) -> None:
    header, _ = split(signed)
    assert len(header["hmac_sha256"]) == 64
    model, info = read_model(signed, key=KEY)
    assert model.same_as(bundled_model)
    assert info.signed and info.verified


def test_without_a_key_the_sha256_only_catches_accidents(unsigned: Path) -> None:
    # The README says so: an edit with a recomputed sha256 is accepted when no key is configured.
    edit_payload_and_rehash(unsigned)
    model = load_model(unsigned, key=None)
    first = next(iter(model.groups.values()))
    assert next(iter(first.items.values())).destination_location == "Floor"


def test_edited_signed_file_is_refused_with_the_key(signed: Path) -> None:
    edit_payload_and_rehash(signed)
    with pytest.raises(ModelFileError, match="signature does not verify with the configured model key"):
        load_model(signed, key=KEY)


def test_edited_header_field_is_refused_with_the_key(signed: Path) -> None:
    header, body = split(signed)
    header["package_version"] = "99"
    signed.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")
    with pytest.raises(ModelFileError, match="signature does not verify"):
        load_model(signed, key=KEY)


def test_file_signed_with_another_key_is_refused(signed: Path) -> None:
    with pytest.raises(ModelFileError, match="modified after signing or signed with another key"):
        load_model(signed, key=OTHER)


def test_unsigned_file_is_refused_while_a_key_is_configured(unsigned: Path) -> None:
    with pytest.raises(ModelFileError, match=rf"is not signed, but a model key is configured \(\${ENV_KEY}"):
        load_model(unsigned, key=KEY)


@pytest.mark.parametrize("signature", [None, 3, "", "0" * 64, "é" * 64, ["a"]])
def test_malformed_signatures_are_refused(signed: Path, signature: object) -> None:
    header, body = split(signed)
    header["hmac_sha256"] = signature
    signed.write_bytes(json.dumps(header).encode() + b"\n" + body + b"\n")
    with pytest.raises(ModelFileError, match="signature does not verify"):
        load_model(signed, key=KEY)


def test_truncated_signed_file_is_refused(signed: Path) -> None:
    raw = signed.read_bytes()
    signed.write_bytes(raw[: len(raw) - 100])
    with pytest.raises(ModelFileError, match="truncated"):
        load_model(signed, key=KEY)


def test_signed_file_without_a_key_loads_with_a_warning(
    signed: Path, bundled_model: PlacementModel, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        model, info = read_model(signed, key=None)
    assert model.same_as(bundled_model)
    assert info.signed and not info.verified
    assert [r.getMessage() for r in caplog.records if r.name == LOGGER] == [
        f"model file {signed} is signed, but no model key is configured (${ENV_KEY} or ${ENV_KEY_FILE}): its "
        "authenticity is not checked, only its checksum"
    ]


def test_unsigned_file_without_a_key_loads_silently(unsigned: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        _, info = read_model(unsigned, key=None)
    assert not info.signed and not info.verified
    assert caplog.records == []


# -- where the key comes from ---------------------------------------------------------------------------------


def test_key_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, bundled_model: PlacementModel, tmp_path: Path
) -> None:
    monkeypatch.setenv(ENV_KEY, KEY.decode())
    path = save_model(bundled_model, tmp_path / "m.json")  # default: the environment's key
    assert "hmac_sha256" in split(path)[0]
    assert load_model(path).same_as(bundled_model)
    monkeypatch.setenv(ENV_KEY, OTHER.decode())
    with pytest.raises(ModelFileError, match="signature does not verify"):
        load_model(path)


def test_key_file_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, bundled_model: PlacementModel, tmp_path: Path
) -> None:
    key_file = tmp_path / "model.key"
    key_file.write_bytes(KEY + b"\n")  # the trailing newline an editor adds is not part of the key
    monkeypatch.setenv(ENV_KEY_FILE, str(key_file))
    path = save_model(bundled_model, tmp_path / "m.json")
    assert load_model(path, key=KEY).same_as(bundled_model)
    assert read_key_file(key_file) == KEY


def test_no_key_configured() -> None:
    assert key_from_environment({}) is None
    assert key_from_environment({ENV_KEY: "", ENV_KEY_FILE: ""}) is None
    assert resolve_key(None) is None


def test_both_variables_set_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=f"both {ENV_KEY} and {ENV_KEY_FILE} are set; set only one"):
        key_from_environment({ENV_KEY: KEY.decode(), ENV_KEY_FILE: str(tmp_path / "k")})


def test_short_key_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=rf"model key from \${ENV_KEY} has 6 bytes; use at least {MIN_KEY_BYTES}"):
        key_from_environment({ENV_KEY: "secret"})
    (tmp_path / "k").write_text("  \n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"model key from key file .*k has 0 bytes"):
        key_from_environment({ENV_KEY_FILE: str(tmp_path / "k")})
    with pytest.raises(ConfigError, match="from the caller has 3 bytes"):
        resolve_key(b"abc")


def test_unreadable_key_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cannot read model key file .*absent\.key"):
        key_from_environment({ENV_KEY_FILE: str(tmp_path / "absent.key")})


def test_key_of_the_wrong_type_is_refused() -> None:
    with pytest.raises(ConfigError, match="a model key must be bytes, got str"):
        resolve_key("text")  # type: ignore[arg-type]


def test_sign_and_verify() -> None:
    mac = sign(KEY, b"message")
    assert verify(KEY, b"message", mac)
    assert not verify(KEY, b"messagE", mac)
    assert not verify(OTHER, b"message", mac)
    assert not verify(KEY, b"message", mac.upper())


# -- the cache ------------------------------------------------------------------------------------------------


@pytest.fixture
def small_csv(tmp_path: Path) -> Path:
    from costmap_learning.demonstrations import DEFAULT_DATA

    lines = DEFAULT_DATA.read_text(encoding="utf-8").splitlines()
    first = lines[1].split(",")
    kept = [r for r in lines[1:] if r.split(",")[1:3] == first[1:3]]
    path = tmp_path / "small.csv"
    path.write_text("\n".join([lines[0], *kept]) + "\n", encoding="utf-8")
    return path


def test_cache_entries_are_signed_and_checked(small_csv: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _, first = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert first.path is not None and "hmac_sha256" in split(first.path)[0]
    _, hit = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert hit.hit
    _, other = load_or_fit(small_csv, cache_dir=cache, key=OTHER)
    assert other.hit is False and "signature does not verify" in other.reason
    _, again = load_or_fit(small_csv, cache_dir=cache, key=OTHER)
    assert again.hit  # the refitted entry was signed with the key now configured


def test_unsigned_cache_entry_is_refitted_once_a_key_is_configured(small_csv: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    load_or_fit(small_csv, cache_dir=cache, key=None)
    _, info = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert info.hit is False and "is not signed" in info.reason
    _, info2 = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert info2.hit


def test_edited_cache_entry_with_recomputed_hash_is_never_served_with_a_key(small_csv: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    original, info = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert info.path is not None
    edit_payload_and_rehash(info.path)
    served, info2 = load_or_fit(small_csv, cache_dir=cache, key=KEY)
    assert info2.hit is False and "signature does not verify" in info2.reason
    assert served.same_as(original)


def test_bad_key_configuration_is_reported_before_any_work(
    small_csv: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(ENV_KEY, "short")
    with pytest.raises(ConfigError, match="use at least 16"):
        load_or_fit(small_csv, cache_dir=tmp_path / "cache")
    assert not (tmp_path / "cache").exists()
