"""The object catalogue: defaults for every VR type of SPEC 2.2, and [objects.*] tables of a vocabulary file."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from costmap_learning.config import load_config
from costmap_learning.errors import ConfigError
from costmap_learning.objects import DEFAULT_OBJECTS, Footprint, ObjectCatalogue, ObjectInfo
from costmap_learning.query.vocabulary import DEFAULT_TYPES, Vocabulary


def test_every_vr_type_of_the_default_vocabulary_has_an_entry() -> None:
    vr_types = {t for types in DEFAULT_TYPES.values() for t in types}
    assert vr_types == set(DEFAULT_OBJECTS)


def test_defaults_classes_sizes_and_symmetry() -> None:
    catalogue = ObjectCatalogue()
    plate = catalogue.get("PlateClassic28")
    assert plate == ObjectInfo("PlateClassic28", "dishes", Footprint("disc", 0.28, 0.28), True)
    assert catalogue.get("BowlLarge").symmetric and catalogue.get("GlassRound").symmetric
    assert catalogue.get("GlassTall").object_class == "drinkware"
    assert catalogue.get("Cup").symmetric  # the handle's direction is no placement choice, see objects.py
    knife = catalogue.get("KnifeTable")
    assert (knife.object_class, knife.symmetric) == ("cutlery", False)
    assert knife.footprint is not None and knife.footprint.shape == "rectangle"
    assert knife.footprint.length > knife.footprint.width
    for shared in ("JaNougatBits", "BaerenMarkeFrischeAlpenmilch38", "HohesCOrange", "KoellnMuesliCranberry"):
        info = catalogue.get(shared)
        assert info.object_class == "shared food" and not info.symmetric
        assert info.footprint is not None and info.footprint.shape == "rectangle"


def test_unknown_type_is_other_without_footprint() -> None:
    assert ObjectCatalogue().get("Teapot") == ObjectInfo("Teapot", "other", None, False)
    assert "Teapot" not in ObjectCatalogue() and "Cup" in ObjectCatalogue()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vocabulary.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_from_file_merges_over_defaults_and_vocabulary_ignores_objects(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        '[types]\nSPOON = ["SpoonSoup"]\nTEAPOT = ["Teapot"]\n\n'
        '[objects.Teapot]\nclass = "shared food"\nfootprint = {shape = "disc", diameter = 0.2}\n\n'
        '[objects.Cup]\nclass = "drinkware"\nsymmetric = false\n'
        'footprint = {shape = "rectangle", length = 0.12, width = 0.09}\n',
    )
    catalogue = ObjectCatalogue.from_file(path)
    assert catalogue.get("Teapot") == ObjectInfo("Teapot", "shared food", Footprint.disc(0.2), False)
    assert catalogue.get("Cup") == ObjectInfo("Cup", "drinkware", Footprint.rectangle(0.12, 0.09), False)
    assert catalogue.get("PlateClassic28") == DEFAULT_OBJECTS["PlateClassic28"]
    assert Vocabulary.from_file(path).types == {"SPOON": ("SpoonSoup",), "TEAPOT": ("Teapot",)}


def test_a_file_without_objects_gives_the_defaults(tmp_path: Path) -> None:
    assert ObjectCatalogue.from_file(_write(tmp_path, '[types]\nBOWL = ["BowlLarge"]\n')) == ObjectCatalogue()


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ('class = "crockery"', r"\[objects\.Cup\]\.class: expected one of"),
        ("symmetric = 1", r"\[objects\.Cup\]\.symmetric: expected true or false"),
        ("colour = 'red'", r"\[objects\.Cup\]: unknown key\(s\) \['colour'\]"),
        ('footprint = {shape = "oval", diameter = 0.1}', r"\[objects\.Cup\]\.footprint\.shape: expected 'disc'"),
        ('footprint = {shape = "disc"}', r"\[objects\.Cup\]\.footprint: missing key 'diameter'"),
        ('footprint = {shape = "disc", diameter = -1}', r"footprint\.diameter: expected a positive number"),
        ('footprint = {shape = "disc", diameter = 0.1, width = 2}', r"unknown key\(s\) \['width'\] for a disc"),
        ('footprint = {shape = "rectangle", length = 0.1}', r"footprint: missing key 'width'"),
        ("footprint = 0.1", r"\[objects\.Cup\]\.footprint: expected \{shape"),
    ],
)
def test_bad_entries_name_table_and_key(tmp_path: Path, entry: str, match: str) -> None:
    path = _write(tmp_path, f'[types]\nCUP = ["Cup"]\n\n[objects.Cup]\n{entry}\n')
    with pytest.raises(ConfigError, match=match):
        ObjectCatalogue.from_file(path)


def test_objects_must_be_tables(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\[objects\.Cup\]: expected a table"):
        ObjectCatalogue.from_file(_write(tmp_path, '[types]\nCUP = ["Cup"]\n\n[objects]\nCup = 3\n'))
    with pytest.raises(ConfigError, match="cannot read vocabulary file"):
        ObjectCatalogue.from_file(tmp_path / "missing.toml")


def test_config_vocabulary_feeds_the_catalogue(tmp_path: Path) -> None:
    _write(tmp_path, '[types]\nBOWL = ["BowlLarge"]\n\n[objects.BowlLarge]\nclass = "dishes"\n')
    config_path = tmp_path / "config.toml"
    config_path.write_text('vocabulary = "vocabulary.toml"\n', encoding="utf-8")
    catalogue = load_config(config_path).catalogue()
    assert catalogue.get("BowlLarge") == ObjectInfo("BowlLarge", "dishes", None, False)
    assert load_config(None).catalogue() == ObjectCatalogue()


def test_footprint_validation() -> None:
    with pytest.raises(ConfigError, match="length == width"):
        Footprint("disc", 0.1, 0.2)
    with pytest.raises(ConfigError, match="positive number"):
        Footprint.rectangle(0.0, 0.1)


def test_the_readme_vocabulary_with_objects_loads_as_a_catalogue(tmp_path: Path) -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in readme.split("```toml\n")[1:]]
    with_objects = [b for b in blocks if "[objects." in b]
    assert with_objects, "the README shows no [objects.*] table"
    for text in with_objects:
        catalogue = ObjectCatalogue.from_file(_write(tmp_path, text))
        assert catalogue.get("BowlLarge").symmetric and catalogue.get("SpoonSoup").object_class == "cutlery"


# -- a typo'd [objects.<VRType>] is a warning with did-you-mean ------------------------------------------


def _unknown_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "costmap_learning.objects" and r.levelname == "WARNING"]


def test_an_objects_table_of_a_typod_type_warns_with_did_you_mean(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = _write(tmp_path, '[types]\nBOWL = ["BowlLarge"]\n\n[objects.BowlLarg]\nclass = "dishes"\n')
    with caplog.at_level(logging.WARNING, logger="costmap_learning.objects"):
        catalogue = ObjectCatalogue.from_file(path)
        ObjectCatalogue.from_file(path)  # read again by the same process: warned once
    messages = _unknown_warnings(caplog)
    assert len(messages) == 1, messages
    assert f"{path} [objects.BowlLarg]: 'BowlLarg' is not a known VR type" in messages[0]
    assert "did you mean 'BowlLarge'?" in messages[0]
    # The entry is kept (a new type is allowed), and the real type keeps its default.
    assert catalogue.get("BowlLarg").object_class == "dishes"
    assert catalogue.get("BowlLarge") == DEFAULT_OBJECTS["BowlLarge"]


def test_an_objects_table_of_a_type_named_in_types_or_known_is_silent(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = _write(
        tmp_path,
        '[types]\nTEAPOT = ["Teapot"]\n\n[objects.Teapot]\nclass = "shared food"\n\n'
        '[objects.Cup]\nclass = "drinkware"\n',
    )
    with caplog.at_level(logging.WARNING, logger="costmap_learning.objects"):
        ObjectCatalogue.from_file(path)
    assert _unknown_warnings(caplog) == []


def test_an_unknown_type_far_from_every_known_one_lists_the_known_types(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="costmap_learning.objects"):
        ObjectCatalogue.from_tables({"Zzzqx": {"class": "other"}}, where="far.toml")
    (message,) = _unknown_warnings(caplog)
    assert "far.toml [objects.Zzzqx]" in message and "known types are PlateClassic28, " in message
