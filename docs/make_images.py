"""Regenerate the README's pictures in docs/images/ from the bundled demonstrations.

Run from the repository root::

    .venv/bin/python docs/make_images.py            # every picture
    .venv/bin/python docs/make_images.py viewer.png # only the named ones

It fits the bundled data and writes small PNGs at 80 dpi. The pictures show one
group of the bundled data, ALICE at BREAKFAST. ``viewer.png`` is a screenshot of the
browser viewer, taken as the browser tests take theirs: the HTTP app on a free
loopback port, Debian's chromium driven headless by Playwright, a bowl placed by a
click and the soup spoon's answer shown.
"""

from __future__ import annotations

import argparse
import io
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from costmap_learning.adapters.plot_cli import save_figure
from costmap_learning.config import Config
from costmap_learning.model.cache import fit_from_file
from costmap_learning.plots import plot_costmap, plot_orientations, plot_table
from costmap_learning.query import Placements

IMAGES = Path(__file__).resolve().parent / "images"
HUMAN, CONTEXT = "ALICE", "BREAKFAST"
DPI = 80
MAX_BYTES = 150_000


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 640}


@contextmanager
def _viewer_server() -> Iterator[str]:
    """The HTTP app over the bundled data on a free loopback port, in a thread; yields its URL."""
    import uvicorn

    from costmap_learning.adapters.http.app import create_app
    from costmap_learning.adapters.http.source import ModelSource

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(ModelSource.from_csv(None)), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        while not server.started:
            if not thread.is_alive():
                raise RuntimeError("the HTTP app did not start")
            thread.join(0.05)
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(10)
        sock.close()


VIEWER_SAMPLES = 8
"""Sampled poses (arrows) in the viewer screenshot."""


def viewer_png(path: Path) -> None:
    """Screenshot the viewer: ALICE's breakfast, a bowl placed by a click, the soup spoon's costmap."""
    from PIL import Image
    from playwright.sync_api import sync_playwright

    with _viewer_server() as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url + "/")
            settled = "() => window.viewer !== undefined && viewer.settled()"
            page.wait_for_function(settled)
            for selector, value in (("#human", HUMAN), ("#context", CONTEXT), ("#requested", "SpoonSoup")):
                page.select_option(selector, value)
                page.wait_for_function(settled)
            page.fill("#n-samples", str(VIEWER_SAMPLES))  # a few arrows: the heat map stays readable
            page.dispatch_event("#n-samples", "change")
            page.wait_for_function(settled)
            page.select_option("#place-type", "BowlLarge")
            bowl = page.evaluate("viewer.state.model.items.BowlLarge.components[2].mean")
            box = page.locator("#canvas").bounding_box()
            px, py = page.evaluate("([x, y]) => viewer.worldToCanvas(x, y)", bowl)
            page.mouse.click(box["x"] + px, box["y"] + py)
            page.wait_for_function("() => viewer.state.placed.length === 1 && viewer.settled()")
            page.mouse.move(0, 0)
            png = page.screenshot()
        finally:
            browser.close()
    # A palette of 256 colours keeps the file small; the picture has few colours besides the heat map.
    image = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=256, dither=Image.Dither.NONE)
    image.save(path, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="the pictures to make (default: all)")
    args = parser.parse_args(argv)
    model, _ = fit_from_file(None, Config())
    placements = Placements(model)
    bowl = model.groups[placements.resolve_group(human=HUMAN, context=CONTEXT)].items["BowlLarge"].destination.means[2]
    placed = [("BOWL", round(float(bowl[0]), 2), round(float(bowl[1]), 2))]
    makers: dict[str, Callable[[Path], None]] = {
        "costmap_spoon.png": lambda path: save_figure(
            plot_costmap(placements, "SPOON", placed=placed, samples=40, seed=0, human=HUMAN, context=CONTEXT),
            path,
            dpi=DPI,
        ),
        "orientations_spoonsoup.png": lambda path: save_figure(
            plot_orientations(placements, "SpoonSoup", human=HUMAN, context=CONTEXT), path, dpi=DPI
        ),
        "table.png": lambda path: save_figure(plot_table(placements, human=HUMAN, context=CONTEXT), path, dpi=DPI),
        "viewer.png": viewer_png,
    }
    unknown = [n for n in args.names if n not in makers]
    if unknown:
        parser.error(f"unknown picture(s) {', '.join(unknown)}; choose from {', '.join(makers)}")
    IMAGES.mkdir(exist_ok=True)
    too_large = []
    for name in args.names or makers:
        path = IMAGES / name
        makers[name](path)
        size = path.stat().st_size
        print(f"wrote {path} ({size / 1000:.0f} kB)")
        if size > MAX_BYTES:
            too_large.append(name)
    if too_large:
        print(f"larger than {MAX_BYTES // 1000} kB: {', '.join(too_large)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
