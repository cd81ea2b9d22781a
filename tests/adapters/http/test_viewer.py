"""The browser viewer served at ``/``, driven in Debian's chromium by Playwright against a live uvicorn.

The page is compared with the API it calls: what it shows for a placed bowl must be exactly what a direct
request for the same placed position answers.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason=f"the browser tests drive Debian's chromium at {CHROMIUM}, which is not installed "
    "(scripts/install.sh installs it: apt-get install chromium)",
)
sync_api = pytest.importorskip("playwright.sync_api", reason="the Python package playwright is not installed")

HUMAN, CONTEXT = "ALICE", "BREAKFAST"
REQUESTED, BOWL = "SpoonSoup", "BowlLarge"
RESOLUTION = 0.01
TABLE_RGB = (222, 196, 150)  # viewer.js TABLE_FILL
SEAT_RGB = (31, 95, 168)  # viewer.js drawSeats, drawn at alpha 0.85
VIEWPORT = {"width": 1400, "height": 900}
TIMEOUT_MS = 30_000


# ---- fixtures ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def api(live_server: Any) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live_server.url, timeout=300) as client:
        yield client


@pytest.fixture(scope="module")
def group(api: httpx.Client) -> dict[str, str]:
    """The bundled data's ALICE / BREAKFAST group, as /api/groups names it."""
    groups = api.get("/api/groups").json()["groups"]
    (g,) = [g for g in groups if g["human"] == HUMAN and g["context"] == CONTEXT]
    return {level: g[level] for level in ("kitchen", "human", "table", "context")}


def _open(browser: Any, live_server: Any, before: Any = None) -> tuple[Any, Any, list[str]]:
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    if before is not None:
        before(page)
    page.goto(live_server.url + "/")
    settle(page)
    return context, page, errors


@pytest.fixture
def page(browser: Any, live_server: Any, group: dict[str, str]) -> Iterator[Any]:
    """The viewer on ALICE's breakfast, asking for the soup spoon, placing bowls."""
    context, page, errors = _open(browser, live_server)
    for level in ("kitchen", "human", "table", "context"):
        page.select_option(f"#{level}", group[level])
        settle(page)
    page.select_option("#requested", REQUESTED)
    page.select_option("#place-type", BOWL)
    settle(page)
    yield page
    context.close()
    assert errors == [], f"the page raised: {errors}"


# ---- helpers -------------------------------------------------------------------------------------------------


def settle(page: Any) -> None:
    """Wait until the page shows the answer to its current question."""
    page.wait_for_function("() => window.viewer !== undefined && viewer.settled()")


def rev(page: Any) -> int:
    return int(page.evaluate("viewer.state.rev"))


def canvas_point(page: Any, x: float, y: float) -> tuple[float, float]:
    """The page coordinates of the map point (x, y), by the page's own transform."""
    box = page.locator("#canvas").bounding_box()
    px, py = page.evaluate("([x, y]) => viewer.worldToCanvas(x, y)", [x, y])
    return box["x"] + px, box["y"] + py


def click_at(page: Any, x: float, y: float, button: str = "left") -> None:
    before = rev(page)
    page.mouse.click(*canvas_point(page, x, y), button=button)
    page.wait_for_function("prev => viewer.state.rev > prev", arg=before)
    settle(page)


def placed_objects(page: Any) -> list[dict[str, Any]]:
    """The placed objects as the page lists them (type, x, y, yaw at full precision)."""
    rows = page.eval_on_selector_all("#placed tbody tr", "rs => rs.map(r => ({...r.dataset}))")
    return [{"type": r["type"], "x": float(r["x"]), "y": float(r["y"]), "yaw": float(r["yaw"])} for r in rows]


def shown_components(page: Any) -> list[dict[str, Any]]:
    rows = page.eval_on_selector_all("#components tbody tr", "rs => rs.map(r => ({...r.dataset}))")
    return [
        {
            "index": int(r["index"]),
            "mean": [float(r["meanX"]), float(r["meanY"])],
            "covariance": [[float(r["covXx"]), float(r["covXy"])], [float(r["covYx"]), float(r["covYy"])]],
            "weight": float(r["weight"]),
            "orientation": {"mean": float(r["yawMean"]), "variance": float(r["yawVariance"])},
        }
        for r in rows
    ]


def request_body(page: Any, group: dict[str, str], placed: list[dict[str, Any]]) -> dict[str, Any]:
    """The costmap request for what the page shows, built here from the page's selectors and placed list."""
    body: dict[str, Any] = {"object_type": page.input_value("#requested"), **group}
    method = page.input_value("#method")
    if method:
        body["method"] = method
    seat = page.input_value("#seat")
    if seat:
        body["seat"] = int(seat)
    body["placed"] = [{"object_type": p["type"], "x": p["x"], "y": p["y"]} for p in placed]
    return body


def assert_page_equals_api(page: Any, api: httpx.Client, group: dict[str, str]) -> dict[str, Any]:
    """The page's answer, component list and heat map equal direct requests for the page's placed objects."""
    body = request_body(page, group, placed_objects(page))
    answer = api.post("/api/costmap", json=body)
    assert answer.status_code == 200, answer.text
    expected = answer.json()
    assert json.loads(page.text_content("#answer")) == expected
    assert page.evaluate("viewer.state.lastRequest") == body
    assert shown_components(page) == [
        {k: c[k] for k in ("index", "mean", "covariance", "weight", "orientation")} for c in expected["components"]
    ]
    assert page.text_content("#answer-step") == expected["step"]
    raster_body = {**body, "resolution": RESOLUTION}
    assert page.evaluate("viewer.state.lastRasterRequest") == raster_body
    raster = api.post("/api/raster", json=raster_body)
    assert raster.status_code == 200, raster.text
    assert page.evaluate("viewer.state.lastRaster") == raster.json()
    return expected


def canvas_pixel(page: Any, x: float, y: float, dx: float = 0.0, dy: float = 0.0) -> tuple[int, int, int]:
    """The canvas colour at the map point (x, y), offset by (dx, dy) CSS pixels."""
    rgba = page.evaluate(
        """([x, y, dx, dy]) => {
            const [px, py] = viewer.worldToCanvas(x, y);
            const c = document.getElementById('canvas');
            const r = window.devicePixelRatio || 1;
            const at = [Math.round((px + dx) * r), Math.round((py + dy) * r)];
            return Array.from(c.getContext('2d').getImageData(at[0], at[1], 1, 1).data);
        }""",
        [x, y, dx, dy],
    )
    return int(rgba[0]), int(rgba[1]), int(rgba[2])


def close_to(rgb: tuple[int, int, int], wanted: tuple[int, int, int], tol: int = 40) -> bool:
    return all(abs(a - b) <= tol for a, b in zip(rgb, wanted, strict=True))


def bowl_means(api: httpx.Client, group: dict[str, str]) -> list[list[float]]:
    model = api.get("/api/model", params=group).json()
    return [c["mean"] for c in model["items"][BOWL]["components"]]


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    """Nested records as "a.b.c" -> value, as the page's Quality table lists them."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        out = {}
        for i, v in enumerate(value):
            out.update(_flatten(v, f"{prefix}.{i}"))
        return out
    return {prefix: value}


# ---- tests ---------------------------------------------------------------------------------------------------


def test_page_loads_the_groups_and_draws_the_table_to_scale(page: Any, api: httpx.Client) -> None:
    groups = api.get("/api/groups").json()
    for level in ("kitchen", "human", "table", "context"):
        options = page.eval_on_selector_all(f"#{level} option", "os => os.map(o => o.value)")
        assert set(options) <= {g[level] for g in groups["groups"]}
    humans = page.eval_on_selector_all("#human option", "os => os.map(o => o.value)")
    assert sorted(humans) == sorted({g["human"] for g in groups["groups"]})
    methods = page.eval_on_selector_all("#method option", "os => os.map(o => o.value)")
    assert methods == groups["methods"]
    # To scale: as many pixels per metre along x as along y, the axes at right angles (turned, never stretched).
    o, ex, ey = (page.evaluate("([x, y]) => viewer.worldToCanvas(x, y)", p) for p in ([0, 0], [1, 0], [0, 1]))
    x_axis, y_axis = (ex[0] - o[0], ex[1] - o[1]), (ey[0] - o[0], ey[1] - o[1])
    assert math.hypot(*x_axis) == pytest.approx(math.hypot(*y_axis), rel=1e-12)
    assert x_axis[0] * y_axis[0] + x_axis[1] * y_axis[1] == pytest.approx(0, abs=1e-9)
    assert x_axis[0] * y_axis[1] - x_axis[1] * y_axis[0] < 0  # seen from above: y is x turned counter-clockwise
    t = groups["table"]
    # The table's corner is drawn in the table's colour, and the page says how the axes point.
    assert "+x points" in page.text_content("#frame-note") and "+y points" in page.text_content("#frame-note")
    assert close_to(canvas_pixel(page, t["x_min"] + 0.01, t["y_min"] + 0.01), TABLE_RGB, tol=2)


def test_click_places_a_bowl_and_the_spoon_answer_equals_the_api(
    page: Any, api: httpx.Client, group: dict[str, str]
) -> None:
    bowl = bowl_means(api, group)[0]
    click_at(page, *bowl)
    placed = placed_objects(page)
    assert [p["type"] for p in placed] == [BOWL]
    # Where it was clicked, to the pixel (and rounded to the millimetre the page sends).
    scale = float(
        page.evaluate(
            "Math.hypot(viewer.worldToCanvas(1, 0)[0] - viewer.worldToCanvas(0, 0)[0], "
            "viewer.worldToCanvas(1, 0)[1] - viewer.worldToCanvas(0, 0)[1])"
        )
    )
    assert math.dist((placed[0]["x"], placed[0]["y"]), bowl) <= 1.5 / scale + 0.001
    answer = assert_page_equals_api(page, api, group)
    assert answer["step"] == "relational"
    assert answer["relations"] and answer["relations"][0]["base_type"] == BOWL
    assert page.locator("#relations li").count() == len(answer["relations"])
    # The sampled poses are the API's for the same request.
    n, seed = int(page.input_value("#n-samples")), int(page.input_value("#seed"))
    samples = api.post("/api/samples", json={**request_body(page, group, placed), "n": n, "seed": seed}).json()
    assert page.evaluate("viewer.state.lastSamples") == samples["samples"]
    assert len(samples["samples"]) == n > 0


def test_dragging_the_bowl_moves_it_and_the_answer_follows(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    means = bowl_means(api, group)
    start = means[0]
    end = max(means, key=lambda m: math.dist(m, start))
    click_at(page, *start)
    first = assert_page_equals_api(page, api, group)
    before = rev(page)
    page.mouse.move(*canvas_point(page, *start))
    page.mouse.down()
    page.mouse.move(*canvas_point(page, *end), steps=8)
    page.mouse.up()
    page.wait_for_function("prev => viewer.state.rev > prev", arg=before)
    settle(page)
    placed = placed_objects(page)
    assert len(placed) == 1 and placed[0]["type"] == BOWL
    assert math.dist((placed[0]["x"], placed[0]["y"]), end) < 0.01
    second = assert_page_equals_api(page, api, group)
    assert second["components"] != first["components"]


def test_right_click_removes_the_bowl(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    bowl = bowl_means(api, group)[0]
    click_at(page, *bowl)
    assert len(placed_objects(page)) == 1
    click_at(page, *bowl, button="right")
    assert placed_objects(page) == []
    answer = assert_page_equals_api(page, api, group)
    assert answer["step"] == "all"


def test_no_free_placement_is_shown_as_the_apis_message(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    page.select_option("#place-type", REQUESTED)
    model = api.get("/api/model", params=group).json()
    for c in model["items"][REQUESTED]["components"]:
        click_at(page, *c["mean"])
    body = request_body(page, group, placed_objects(page))
    direct = api.post("/api/costmap", json=body)
    assert direct.status_code == 409
    assert page.get_attribute("#status", "data-outcome") == "nowhere"
    # "Nowhere" is an answer, shown as information, not as a (red) error.
    assert page.text_content("#info") == f"nowhere left for {REQUESTED}: {direct.json()['detail']}"
    assert page.text_content("#error") == ""
    assert page.evaluate("viewer.state.lastAnswer") is None
    # Freeing a place clears it.
    click_at(page, *model["items"][REQUESTED]["components"][0]["mean"], button="right")
    assert page.get_attribute("#status", "data-outcome") == "answer"
    assert page.text_content("#info") == ""


def test_placed_rectangle_is_drawn_turned_by_its_yaw(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    knife = "KnifeTable"
    model = api.get("/api/model", params=group).json()
    fp = model["footprints"][knife]
    assert fp["shape"] == "rectangle" and fp["length"] > 3 * fp["width"]
    c = model["items"][knife]["components"][0]
    page.select_option("#place-type", knife)
    page.fill("#n-samples", "0")
    page.dispatch_event("#n-samples", "change")
    settle(page)
    click_at(page, *c["mean"])
    (placed,) = placed_objects(page)
    # A new object takes the mean yaw of its type's nearest learned component.
    assert placed["yaw"] == c["orientation_mean"]
    x, y, yaw = placed["x"], placed["y"], placed["yaw"]
    # By geometry, not by colour (a pixel's colour depends on the heat map under it): the path the page draws
    # for the footprint holds the points along the yaw out to near half its length, and as far across the
    # yaw it does not. A footprint drawn unturned (or turned by 90 degrees) fails one of the two.
    c, s = math.cos(yaw), math.sin(yaw)

    def inside(u: float, v: float) -> bool:
        """Whether (u, v) in the object's own frame (u along its yaw) is inside the drawn footprint."""
        return bool(
            page.evaluate("([x, y]) => viewer.footprintContains(0, x, y)", [x + u * c - v * s, y + u * s + v * c])
        )

    half_length, half_width = fp["length"] / 2, fp["width"] / 2
    for u in (-0.9 * half_length, -0.4 * half_length, 0.4 * half_length, 0.9 * half_length):
        assert inside(u, 0.0), u
        assert inside(u, 0.8 * half_width), u
        assert not inside(u, 1.5 * half_width + 0.005), u
    assert not inside(1.1 * half_length, 0.0)
    for d in (0.4 * fp["length"], 0.9 * half_length):
        assert not inside(0.0, d) and not inside(0.0, -d), d

    # The mouse wheel over it turns it by 15 degrees; the question (positions only) does not change.
    before = rev(page)
    page.mouse.move(*canvas_point(page, x, y))
    page.mouse.wheel(0, -100)
    page.wait_for_function(f"() => Number(document.querySelector('#placed tbody tr').dataset.yaw) !== {yaw!r}")
    (turned,) = placed_objects(page)
    diff = math.remainder(turned["yaw"] - yaw, 2 * math.pi)
    assert diff == pytest.approx(math.pi / 12)
    assert rev(page) == before


def test_screenshot_is_not_blank_and_shows_the_table(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    image_module = pytest.importorskip("PIL.Image")
    click_at(page, *bowl_means(api, group)[0])
    png = page.screenshot(full_page=True)
    image = image_module.open(io.BytesIO(png)).convert("RGB")
    pixels = np.asarray(image, dtype=np.int64).reshape(-1, 3)
    colours = len(np.unique(pixels, axis=0))
    table = int((np.abs(pixels - np.array(TABLE_RGB)) <= 2).all(axis=1).sum())
    r, g, b = pixels.T
    hot = int(((r > 180) & (g < 170) & (b < 100)).sum())
    assert colours > 200, f"the screenshot is (nearly) one colour: {colours} colours"
    assert table > 0.05 * len(pixels), f"the table colour covers only {table} of {len(pixels)} pixels"
    assert hot > 200, f"no heat map: {hot} hot pixels"


def assert_seats_drawn(page: Any, seats: list[dict[str, Any]]) -> None:
    """Each seat's disc is drawn in the seat blue, away from its number and its frame's axes."""
    for seat in seats:
        f = float(seat["facing"])
        away = (-(math.cos(f) - math.sin(f)), -(math.sin(f) + math.cos(f)))  # opposite to +x and +y of the seat
        o, tip = (page.evaluate("([x, y]) => viewer.worldToCanvas(x, y)", p) for p in ([0, 0], list(away)))
        dx, dy = (tip[0] - o[0], tip[1] - o[1])
        dx, dy = (7.5 * v / math.hypot(dx, dy) for v in (dx, dy))
        assert close_to(canvas_pixel(page, seat["x"], seat["y"], dx=dx, dy=dy), SEAT_RGB, tol=45), seat
        assert not close_to(canvas_pixel(page, seat["x"], seat["y"], dx=4 * dx, dy=4 * dy), SEAT_RGB, tol=45)


def test_seats_from_the_model_are_drawn(
    browser: Any, live_server: Any, api: httpx.Client, group: dict[str, str]
) -> None:
    """Seats in the shape /api/model gives them, injected into the answer so the drawing is tested alone."""
    t = api.get("/api/groups").json()["table"]
    seat = {"name": "S", "x": (t["x_min"] + t["x_max"]) / 2, "y": (t["y_min"] + t["y_max"]) / 2, "facing": 0.5}

    def with_seat(route: Any) -> None:
        response = route.fetch()
        body = response.json()
        body["seats"] = [seat]
        route.fulfill(response=response, json=body)

    context, page, errors = _open(browser, live_server, before=lambda p: p.route("**/api/model?*", with_seat))
    try:
        assert page.evaluate("viewer.state.model.seats") == [seat]
        assert_seats_drawn(page, [seat])
    finally:
        context.close()
    assert errors == []


def test_learned_seats_are_drawn(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    methods = page.eval_on_selector_all("#method option", "os => os.map(o => o.value)")
    if "place_settings" not in methods:
        pytest.skip(f"the server offers no place_settings method (methods: {methods})")
    seats = api.get("/api/model", params={**group, "method": "place_settings"}).json()["seats"]
    assert seats, "place_settings learned no seats on the bundled data"
    page.select_option("#method", "place_settings")
    settle(page)
    assert page.evaluate("viewer.state.model.seats") == seats
    assert_seats_drawn(page, seats)
    # Asking for one seat: the request names it, and the answer is the API's for that seat.
    options = page.eval_on_selector_all("#seat option", "os => os.map(o => o.value)")
    assert options == ["", *(str(i) for i in range(len(seats)))]
    answers = []
    for i in range(len(seats)):
        page.select_option("#seat", str(i))
        settle(page)
        assert page.evaluate("viewer.state.lastRequest.seat") == i
        answers.append(assert_page_equals_api(page, api, group))
    assert len({json.dumps(a["components"]) for a in answers}) == len(seats), "every seat gets its own answer"


def test_set_the_table_places_the_apis_demo_object_by_object(
    page: Any, api: httpx.Client, group: dict[str, str]
) -> None:
    page.evaluate("viewer.state.demoDelay = 0")
    params = {**group, "seed": page.input_value("#seed")}
    method = page.input_value("#method")
    if method:
        params["method"] = method
    demo = api.get("/api/demo", params=params).json()
    page.click("#set-table")
    page.wait_for_function(
        "n => viewer.state.demo === null && viewer.state.placed.length === n && viewer.settled()",
        arg=len(demo["steps"]),
    )
    placed = placed_objects(page)
    assert [(p["type"], p["x"], p["y"], p["yaw"]) for p in placed] == [
        (s["object_type"], s["x"], s["y"], s["yaw"]) for s in demo["steps"]
    ]
    assert page.locator("#demo-steps li").count() == len(demo["steps"])
    assert f"{len(demo['steps'])} objects placed" in page.text_content("#demo-summary")
    if page.get_attribute("#status", "data-outcome") == "answer":
        assert_page_equals_api(page, api, group)
    else:  # every place of the requested type is taken: information, not an error
        assert page.get_attribute("#status", "data-outcome") == "nowhere"
        assert page.text_content("#error") == ""
        assert page.text_content("#info").startswith(f"nowhere left for {page.input_value('#requested')}: ")


def test_component_ellipses_are_stroked_over_a_dark_halo(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    click_at(page, *bowl_means(api, group)[0])
    strokes = page.evaluate(
        """() => {
            const proto = CanvasRenderingContext2D.prototype;
            const { ellipse, stroke, beginPath } = proto;
            const out = [];
            let last = null;
            proto.ellipse = function (...a) { last = out.length; out.push([]); return ellipse.apply(this, a); };
            proto.stroke = function (...a) {
                const dash = this.getLineDash().length;
                if (last !== null) out[last].push([String(this.strokeStyle), this.lineWidth, dash]);
                return stroke.apply(this, a);
            };
            proto.beginPath = function (...a) { last = null; return beginPath.apply(this, a); };
            try { viewer.changed(); } finally { Object.assign(proto, { ellipse, stroke, beginPath }); }
            return out;
        }"""
    )
    settle(page)
    assert any(not s[0][2] for s in strokes), "no solid ellipse drawn"
    for halo_then_colour in strokes:
        assert len(halo_then_colour) == 2, halo_then_colour
        (halo, halo_width, dashes), (_colour, width, _) = halo_then_colour
        assert halo == ("rgba(30, 30, 30, 0.3)" if dashes else "rgba(30, 30, 30, 0.6)")
        assert halo_width > width


def test_quality_shows_the_evaluation_or_why_it_is_not_available(page: Any, api: httpx.Client) -> None:
    page.click("#quality")
    page.wait_for_function("() => document.getElementById('quality-body').dataset.state !== 'busy'", timeout=600_000)
    direct = api.get("/api/evaluate")
    text = page.text_content("#quality-body")
    if direct.status_code == 200:
        assert page.get_attribute("#quality-body", "data-state") == "ready"
        report = direct.json()
        cells = page.eval_on_selector_all("#quality-table td", "tds => tds.map(t => ({...t.dataset}))")
        shown = {(c["method"], c["metric"]): c["value"] for c in cells}
        numbers = 0
        for m in report["methods"]:
            for metric, value in _flatten(m).items():
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    assert float(shown[(m["method"], metric)]) == value, (m["method"], metric)
                    numbers += 1
        assert numbers > 0
    else:
        assert page.get_attribute("#quality-body", "data-state") == "error"
        assert direct.json()["detail"] in text


def test_choosing_another_human_asks_for_that_group(page: Any, api: httpx.Client, group: dict[str, str]) -> None:
    humans = page.eval_on_selector_all("#human option", "os => os.map(o => o.value)")
    other = next(h for h in humans if h != group["human"])
    page.select_option("#human", other)
    settle(page)
    answer = json.loads(page.text_content("#answer"))
    assert answer["group"]["human"] == other
    names = {level: page.input_value(f"#{level}") for level in ("kitchen", "human", "table", "context")}
    assert_page_equals_api(page, api, names)


def test_method_and_requested_type_selectors_change_the_question(
    page: Any, api: httpx.Client, group: dict[str, str]
) -> None:
    click_at(page, *bowl_means(api, group)[0])
    methods = page.eval_on_selector_all("#method option", "os => os.map(o => o.value)")
    for method in methods:  # each method is fitted on first use: done here, so the page's waits are not the fits'
        assert api.get("/api/model", params={**group, "method": method}).status_code == 200
    for method in methods:
        page.select_option("#method", method)
        settle(page)
        assert page.evaluate("viewer.state.lastRequest.method") == method
        assert page.evaluate("viewer.state.model.method") == method
        assert_page_equals_api(page, api, group)
    page.select_option("#requested", "Cup")
    settle(page)
    answer = assert_page_equals_api(page, api, group)
    assert answer["object_type"] == "Cup"


def test_heat_map_is_drawn_where_the_raster_says(page: Any) -> None:
    """Cells of the raster the page got are drawn at their map position: rows along +y, columns along +x."""
    page.uncheck("#all-types")
    page.fill("#n-samples", "0")
    page.dispatch_event("#n-samples", "change")
    settle(page)
    assert page.evaluate("viewer.state.lastAnswer.components.length") > 1  # several peaks: a flip would show
    counts = page.evaluate(
        """() => {
            const r = viewer.state.lastRaster, t = viewer.state.table;
            const ctx = document.getElementById('canvas').getContext('2d');
            const dpr = window.devicePixelRatio || 1;
            const table = [222, 196, 150];
            const out = {hot: 0, hotDrawn: 0, zero: 0, zeroBare: 0};
            for (let row = 0; row < r.rows; row += 1) {
                for (let col = 0; col < r.columns; col += 1) {
                    const v = r.values[row * r.columns + col];
                    const x = r.bottom_left[0] + (col + 0.5) * r.resolution;
                    const y = r.bottom_left[1] + (row + 0.5) * r.resolution;
                    if (x < t.x_min || x > t.x_max || y < t.y_min || y > t.y_max) continue;
                    const [px, py] = viewer.worldToCanvas(x, y);
                    const d = ctx.getImageData(Math.floor(px * dpr), Math.floor(py * dpr), 1, 1).data;
                    const bare = Math.max(...table.map((c, i) => Math.abs(c - d[i]))) <= 2;
                    if (v > 0.5) { out.hot += 1; if (!bare) out.hotDrawn += 1; }
                    if (v === 0) { out.zero += 1; if (bare) out.zeroBare += 1; }
                }
            }
            return out;
        }"""
    )
    assert counts["hot"] > 10 and counts["zero"] > 100, counts
    assert counts["hotDrawn"] >= 0.95 * counts["hot"], counts
    assert counts["zeroBare"] >= 0.8 * counts["zero"], counts


def test_bad_input_shows_the_servers_message_and_the_page_recovers(
    page: Any, api: httpx.Client, group: dict[str, str]
) -> None:
    page.fill("#n-samples", "20000")  # over the API's cap of samples per request
    page.dispatch_event("#n-samples", "change")
    settle(page)
    body = {**request_body(page, group, placed_objects(page)), "n": 20000, "seed": 0}
    direct = api.post("/api/samples", json=body)
    assert direct.status_code == 422
    assert page.get_attribute("#status", "data-outcome") == "error"
    assert direct.json()["detail"] in page.text_content("#error")
    page.fill("#n-samples", "30")
    page.dispatch_event("#n-samples", "change")
    settle(page)
    assert page.get_attribute("#status", "data-outcome") == "answer"
    assert page.text_content("#error") == ""
    assert_page_equals_api(page, api, group)
