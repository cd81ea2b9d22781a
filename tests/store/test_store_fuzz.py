"""Arbitrary rows given to ``add_rows`` end in the package's own errors or in rows that round-trip exactly."""

from __future__ import annotations

import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from costmap_learning.config import ColumnNames
from costmap_learning.demonstrations import load_demonstrations
from costmap_learning.errors import CostmapLearningError
from costmap_learning.store import open_store

NAMES = ColumnNames()
FIELDS = [*NAMES.required, NAMES.arm, "note"]
VALUES = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["NIL", "", " 1.5 ", "nan", "inf", "-3.2", "1e5", "4", '"q"', "a,b"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.none(),
    st.booleans(),
)
ROW = st.dictionaries(st.sampled_from(FIELDS), VALUES, min_size=len(NAMES.required) - 1, max_size=len(FIELDS))
GOOD = {c: "1.0" for c in NAMES.numeric} | {c: "X" for c in NAMES.required if c not in NAMES.numeric}


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.lists(st.one_of(ROW, ROW.map(lambda r: GOOD | r)), min_size=1, max_size=4))
def test_add_rows_takes_anything_without_crashing(rows: list[dict[str, object]]) -> None:
    with tempfile.TemporaryDirectory() as tmp, open_store(Path(tmp) / "s.db") as store:
        try:
            result = store.add_rows(rows, source="fuzz")  # type: ignore[arg-type]
        except CostmapLearningError:
            assert (store.count(), store.revision()) == (0, 0)  # all or nothing
            return
        assert result.added == len(rows) == store.count()
        exported = Path(tmp) / "e.csv"
        store.export_csv(exported)
        with open_store(Path(tmp) / "again.db") as again:
            again.import_csv(exported)
            assert again.content_version() == store.content_version()
        try:
            from_file = load_demonstrations(exported)[0]
        except CostmapLearningError:
            return  # e.g. every row has a missing value: the loader keeps none... and says so
        demos = store.load()
        assert demos.line.tolist() == from_file.line.tolist()
        assert demos.to_xy.tolist() == from_file.to_xy.tolist()
