"""The site in a real browser: Debian's Chromium driven by Playwright, WebGL by SwiftShader.

The built sites are served by a loopback ``http.server`` under a ``/<repo>/`` prefix, as GitHub
Pages serves a project site. Every request that does not go to 127.0.0.1 is aborted and recorded,
and the test that made it fails. Every wait has a timeout, so a broken page fails in seconds
instead of hanging the suite.
"""

from __future__ import annotations

import functools
import http.server
import io
import math
import re
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import urljoin

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from site_demo import HOSTILE, built_site, wait_for  # noqa: E402

import playwright.sync_api as playwright_api  # noqa: E402
from conftest import missing_tool  # noqa: E402
from sitegen.render.format import fmt  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():  # pragma: no cover - the project's machines have it
    missing_tool("Debian's /usr/bin/chromium is not installed", module_level=True)

REPO = "sitegen-companion"          # the sub-path a GitHub Pages project site lives under
TIMEOUT_MS = 20_000
CHROMIUM_ARGS = [
    "--no-sandbox",                                  # we run as root in a container
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",  # software WebGL for model-viewer
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-first-run", "--disable-quic", "--disable-default-apps", "--no-default-browser-check",
]


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - base-class signature
        pass


class _Server(http.server.ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request, client_address):
        # A page left while a mesh or poster was still coming closes its connection: the
        # browser's choice, not a fault of the site (a test's own checks report real ones).
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """Both sites under http://127.0.0.1:<port>/<kind>/<REPO>/ (symlinks into the built sites)."""
    root = tmp_path_factory.mktemp("serve")
    for kind in ("demo", "study"):
        (root / kind).mkdir()
        (root / kind / REPO).symlink_to(built_site(kind, tmp_path_factory).site, target_is_directory=True)
    handler = functools.partial(_Quiet, directory=str(root))
    httpd = _Server(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()
    thread.join(timeout=5)


@pytest.fixture(scope="module")
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True,
                              timeout=TIMEOUT_MS)
        yield b
        b.close()


class Watch:
    """Console errors, page errors and requests that tried to leave 127.0.0.1."""

    def __init__(self):
        self.errors: list[str] = []
        self.outside: list[str] = []
        self.failed: list[str] = []


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 900}, service_workers="block")
    watch = Watch()

    def route(r):
        url = r.request.url
        if url.startswith(("http://127.0.0.1:", "data:", "blob:", "file://")):
            r.continue_()
        else:
            watch.outside.append(url)
            r.abort()

    context.route("**/*", route)
    pg = context.new_page()
    pg.set_default_timeout(TIMEOUT_MS)
    pg.on("console", lambda m: watch.errors.append(f"console {m.type}: {m.text}")
          if m.type == "error" else None)
    pg.on("pageerror", lambda e: watch.errors.append(f"pageerror: {e}"))
    # ERR_ABORTED is a request the next navigation cancelled, not a missing file; a missing file
    # is an HTTP error status, recorded from the responses.
    pg.on("requestfailed", lambda r: watch.failed.append(f"{r.url}: {r.failure}")
          if "ERR_ABORTED" not in (r.failure or "") else None)
    pg.on("response", lambda r: watch.failed.append(f"{r.url}: HTTP {r.status}")
          if r.status >= 400 else None)
    pg.watch = watch
    yield pg
    context.close()
    # Whatever a test did, nothing may have tried to leave the machine.
    assert watch.outside == [], f"requests left 127.0.0.1: {watch.outside}"


def _pages(site: Path) -> list[str]:
    return sorted(str(p.relative_to(site)) for p in site.rglob("*.html"))


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_every_page_loads_cleanly(kind, server, page, tmp_path_factory):
    """Every page of the site loads under /<repo>/ with no console error, no page error, no
    failed request and no request leaving 127.0.0.1."""
    site = built_site(kind, tmp_path_factory).site
    names = _pages(site)
    assert len(names) >= 5
    for name in names:
        response = page.goto(f"{server}/{kind}/{REPO}/{name}", wait_until="load")
        assert response is not None and response.ok, name
        # Lazy images load only when scrolled to; make them eager and wait until each decoded.
        page.evaluate("() => document.querySelectorAll('img').forEach(i => i.loading = 'eager')")
        page.wait_for_function("() => [...document.images].every(i => i.complete)")
        broken = page.evaluate("() => [...document.images].filter(i => !i.naturalWidth).map(i => i.src)")
        assert broken == [], f"{name}: images that did not decode: {broken}"
        assert page.watch.errors == [], f"{name}: {page.watch.errors}"
        assert page.watch.failed == [], f"{name}: {page.watch.failed}"
        assert page.watch.outside == [], f"{name}: {page.watch.outside}"


_LOAD_COUNTER = """() => {
  window.__loads = {};
  document.querySelectorAll('model-viewer').forEach(v => v.addEventListener('load', () => {
    const c = v.closest('.card').dataset.crop; window.__loads[c] = (window.__loads[c] || 0) + 1;
  }));
}"""


def _open_gallery(page, server, *, fetch_viewer: bool = True):
    """The demo gallery, counting each viewer's load events. model-viewer is fetched at a
    reader's first sign of interest in 3D: ``fetch_viewer`` gives that sign at once (a pointer
    over the first viewer) and waits until it is defined; without it the test gives its own."""
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    page.evaluate(_LOAD_COUNTER)   # listeners on a viewer not yet defined see it once it is
    if fetch_viewer:
        page.locator(".viewer-box").first.hover()
        page.wait_for_function("() => customElements.get('model-viewer') !== undefined")


def _reveal(page, crop: str, loads: int = 1) -> None:
    card = page.locator(f"#card-{crop}")
    card.scroll_into_view_if_needed()
    card.locator(".reveal").click()
    page.wait_for_function("([c, n]) => (window.__loads[c] || 0) >= n", arg=[crop, loads])


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)


#: A pixel "has a hue" when its channels spread by more than this (8-bit RGB). The viewer's
#: background and the grey of dropped vertices spread by 0-10 and lossless PNG adds no noise;
#: RdBu_r and viridis spread by 40-200 except RdBu_r's near-white middle (|H| ~ 0), which is
#: rightly not counted as colour.
HUE_MIN = 40


def _saturated(rgb: np.ndarray) -> int:
    """Pixels with a clear hue (channel spread > HUE_MIN)."""
    return int(((rgb.max(axis=2) - rgb.min(axis=2)) > HUE_MIN).sum())


def _palette(name: str) -> np.ndarray:
    from matplotlib import colormaps

    return np.round(colormaps[name](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.float32)


def _closer_to(rgb: np.ndarray, name: str, other: str, margin: float = 12.0) -> int:
    """Coloured pixels nearer to colormap ``name`` than to ``other`` by ``margin`` (RGB units).

    The GLBs are unlit and drawn without tone mapping, so a mesh pixel is a colormap colour (up to
    anti-aliasing): classifying pixels by their nearest palette tells which channel is shown. The
    margin, 12 levels (5 % of the range), is well above the 1-2 levels of 8-bit and sRGB rounding,
    so a pixel counts only when it clearly belongs to one palette; blends of mesh and background
    at the silhouette, which may sit between the palettes, are left out.
    """
    pixels = rgb.reshape(-1, 3)
    pixels = pixels[(pixels.max(axis=1) - pixels.min(axis=1)) > HUE_MIN].astype(np.float32)
    if not len(pixels):
        return 0

    def nearest(palette):
        return np.sqrt(((pixels[:, None, :] - palette[None, :, :]) ** 2).sum(axis=2)).min(axis=1)

    return int((nearest(_palette(name)) + margin < nearest(_palette(other))).sum())


def test_model_viewer_is_fetched_only_when_a_reader_turns_to_3d(server, page, tmp_path_factory):
    """A reader who only looks at the posters never downloads model-viewer (1 MB of script):
    the page draws each poster itself, at the place and size model-viewer draws it (the mesh's
    outline within 2 px), and fetches the script at the first pointer over a viewer."""
    crop = built_site("demo", tmp_path_factory).catalog.entries[0].crop
    scripts = []
    page.on("request", lambda r: scripts.append(r.url) if "model-viewer" in r.url else None)
    _open_gallery(page, server, fetch_viewer=False)
    viewer = page.locator(f"#card-{crop} model-viewer")
    page.wait_for_function("v => v.getAttribute('poster')", arg=viewer.element_handle())
    page.wait_for_load_state("networkidle")
    page.mouse.move(0, 0)
    assert scripts == [] and page.evaluate("() => !customElements.get('model-viewer')")
    poster = viewer.get_attribute("poster")
    drawn = viewer.evaluate("v => getComputedStyle(v).backgroundImage")
    assert drawn == f'url("{urljoin(page.url, poster)}")', (drawn, poster)
    own = _silhouette(_png(viewer.screenshot()))
    page.locator(f"#card-{crop} .viewer-box").hover()
    page.wait_for_function("() => customElements.get('model-viewer') !== undefined")
    assert len(scripts) == 1 and scripts[0].endswith("vendor/model-viewer.min.js"), scripts
    # model-viewer's own poster is shown once its image has decoded; then it hides the page's.
    page.wait_for_function("v => { const s = v.shadowRoot && v.shadowRoot.querySelector("
                           "'.slot.poster'); return s && s.classList.contains('show'); }",
                           arg=viewer.element_handle())
    page.wait_for_timeout(500)   # the poster's fade-in is over
    page.mouse.move(0, 0)
    theirs = _silhouette(_png(viewer.screenshot()))
    print(f"\n{crop}: poster outline drawn by the page {own}, by model-viewer {theirs}")
    assert max(abs(a - b) for a, b in zip(own, theirs)) <= 2, (own, theirs)
    assert viewer.evaluate("v => getComputedStyle(v).backgroundImage") == "none"
    assert page.watch.errors == []


def test_each_gallery_viewer_fires_load_once_revealed(server, page, tmp_path_factory):
    """Every card's viewer, once revealed ('Show 3D'), fires model-viewer's load event."""
    crops = [e.crop for e in built_site("demo", tmp_path_factory).catalog]
    _open_gallery(page, server)
    for crop in crops:
        _reveal(page, crop)
    loads = page.evaluate("() => window.__loads")
    assert sorted(loads) == sorted(crops) and all(v == 1 for v in loads.values())
    assert page.watch.errors == []


def _silhouette(rgb: np.ndarray) -> tuple[int, int, int, int]:
    """Bounding box (x0, y0, x1, y1) of the pixels that differ from the viewer's background
    (#f4f4f2) by more than 12 levels in some channel: the mesh, whatever its colours."""
    mask = (np.abs(rgb - np.array([0xF4, 0xF4, 0xF2])).max(axis=2) > 12)
    ys, xs = np.nonzero(mask)
    assert len(xs), "nothing but background"
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def test_the_3d_view_replaces_the_poster_at_its_size_and_nothing_moves(server, page,
                                                                       tmp_path_factory):
    """The poster is drawn with the viewer's own camera: once 'Show 3D' has loaded, the mesh
    fills the same box as on the poster (within 3 % of its width and height, and its centre
    within 3 px; measured 0-2 % over every demo card before this test was written, against
    13-43 % smaller with the orthographic poster), and the card's content under the viewer
    stays where it was (the button keeps its room once hidden; it moved up 36.8 px). The gap
    channel is compared: curvature's pale middle is too near the background to outline."""
    built = built_site("demo", tmp_path_factory)
    crops = built.store.read_per_crop().sort_values(["gap_bounded_frac", "crop"])["crop"][:3]
    _open_gallery(page, server)
    for n, crop in enumerate(crops):
        card = page.locator(f"#card-{crop}")
        card.scroll_into_view_if_needed()
        card.locator("button.channel[data-channel='gap']").click()
        viewer = card.locator("model-viewer")
        page.wait_for_function("v => v.getAttribute('poster') && v.getAttribute('poster')"
                               ".endsWith('gap.png')", arg=viewer.element_handle())
        page.wait_for_timeout(500)
        below = "el => el.getBoundingClientRect().top - el.closest('.card').getBoundingClientRect().top"
        stats_before = card.locator(".card-stats").evaluate(below)
        page.mouse.move(0, 0)
        poster = _silhouette(_png(viewer.screenshot()))
        # model-viewer's progress bar is a grey line across the viewer's top: the box measured
        # is the mesh's, so the bar is given no height. Waiting for it to fade was not enough:
        # the model shows while the bar is still 0 px wide, and 50 ms later the bar fills the
        # width at full opacity for a second before it fades (measured 3 of 3 times here). CI
        # once read two screenshots of it in a row, and outlined bar and mesh together.
        viewer.evaluate("v => v.style.setProperty('--progress-bar-height', '0px')")
        _reveal(page, crop)
        page.wait_for_function("v => v.modelIsVisible", arg=viewer.element_handle())
        page.wait_for_timeout(500)  # the poster's fade is over
        assert card.locator(".card-stats").evaluate(below) == stats_before, crop
        page.mouse.move(0, 0)  # no pointer over the viewer
        # On a slow machine the software renderer can still be drawing its first frames: the
        # view is read once two screenshots in a row outline the same box (at most 10 s).
        shot = viewer.screenshot()
        view, previous = _silhouette(_png(shot)), None
        for _ in range(20):
            if view == previous:
                break
            page.wait_for_timeout(500)
            previous, shot = view, viewer.screenshot()
            view = _silhouette(_png(shot))
        (Path(tmp_path_factory.getbasetemp()) / f"viewer-{crop}-3d.png").write_bytes(shot)
        size = [(v[2] - v[0]) / (p[2] - p[0]) for v, p in ((view, poster),)] + \
               [(view[3] - view[1]) / (poster[3] - poster[1])]
        centre = [abs((view[i] + view[i + 2]) - (poster[i] + poster[i + 2])) / 2 for i in (0, 1)]
        print(f"\n{crop}: poster box {poster}, 3D box {view}: width x{size[0]:.3f}, height "
              f"x{size[1]:.3f}, centre off by {centre}")
        assert all(0.97 <= r <= 1.03 for r in size), (crop, poster, view)
        assert max(centre) <= 3, (crop, poster, view)
    assert page.watch.errors == []


def test_viewer_shows_coloured_mesh_and_channel_switch_changes_it(server, page, tmp_path_factory):
    """A revealed viewer's pixels are the coloured mesh (not the poster, not blank); switching to
    the gap channel changes src, fires a second load and turns the mesh viridis (pixels are
    classified by their nearest colormap colour)."""
    built = built_site("demo", tmp_path_factory)
    # The crop whose gap channel is most complete (lowest bd-clip), so its viridis shows.
    crop = built.store.read_per_crop().sort_values(["gap_bounded_frac", "crop"])["crop"].iloc[0]
    _open_gallery(page, server)
    viewer = page.locator(f"#card-{crop} model-viewer")
    viewer.scroll_into_view_if_needed()
    poster = _png(viewer.screenshot())
    _reveal(page, crop)
    page.wait_for_function("v => v.modelIsVisible", arg=viewer.element_handle())
    page.wait_for_timeout(300)  # let the first frame after the poster fades reach the canvas
    shot = viewer.screenshot()
    out = Path(tmp_path_factory.getbasetemp()) / "viewer-curvature.png"
    out.write_bytes(shot)
    curvature = _png(shot)
    area = curvature.shape[0] * curvature.shape[1]
    changed = (np.abs(curvature - poster).max(axis=2) > 30).mean()
    rdbu, viridis = _closer_to(curvature, "RdBu_r", "viridis"), _closer_to(curvature, "viridis", "RdBu_r")
    print(f"\nviewer {curvature.shape[1]}x{curvature.shape[0]}: coloured "
          f"{_saturated(curvature) / area:.3f} of the pixels, changed from the poster {changed:.3f}; "
          f"nearest RdBu_r {rdbu}, nearest viridis {viridis}")
    # Bounds well under what was measured (coloured 0.056, changed 0.054 of the pixels: the
    # poster is drawn with the viewer's camera, so only its light shading differs from the unlit
    # view; 0.115 when it shaded down to 55 %), so another crop or renderer version passes, while
    # a blank, grey or poster-only viewer (0) fails.
    assert _saturated(curvature) > 0.02 * area, "no coloured mesh pixels in the viewer"
    assert changed > 0.02, "the viewer still shows the poster"
    assert viewer.evaluate("v => !v.shadowRoot.querySelector('.slot.poster').classList.contains('show')")
    # Curvature is RdBu_r: at least 90 % of the classified pixels (measured 100 %); the rest allows
    # for silhouette blends that happen to fall nearer viridis.
    assert rdbu > 9 * viridis

    src_before = viewer.get_attribute("src")
    page.locator(f"#card-{crop} button.channel[data-channel='gap']").click()
    page.wait_for_function("([c, n]) => (window.__loads[c] || 0) >= n", arg=[crop, 2])
    assert viewer.get_attribute("src") != src_before and viewer.get_attribute("src").endswith("gap.glb")
    # The alt text names the channel as its colour bar does, unit included.
    label = page.locator(f"#card-{crop} button.channel[data-channel='gap']").get_attribute("data-label")
    assert "nm" in label and viewer.get_attribute("alt").endswith(f"coloured by {label}")
    page.wait_for_timeout(300)
    gap = _png(viewer.screenshot())
    (out.parent / "viewer-gap.png").write_bytes(viewer.screenshot())
    viridis, rdbu = _closer_to(gap, "viridis", "RdBu_r"), _closer_to(gap, "RdBu_r", "viridis")
    redrawn = (np.abs(gap - curvature).max(axis=2) > 30).mean()
    print(f"gap: nearest viridis {viridis / area:.3f} of the pixels, nearest RdBu_r {rdbu}, "
          f"changed from the curvature view {redrawn:.3f}")
    # Measured: 0.12 of the pixels viridis, 99 % of the classified ones; bounds as above.
    assert viridis > 0.05 * area, "gap channel is not drawn in viridis"
    assert viridis > 9 * rdbu
    assert redrawn > 0.05
    # The colour bar follows the channel.
    visible = page.locator(f"#card-{crop} .colorbar:not([hidden])")
    assert visible.count() == 1 and visible.get_attribute("data-channel") == "gap"
    assert page.watch.errors == []


def test_filters_hide_and_show_cards(server, page, tmp_path_factory):
    """Each filter shows exactly the cards of its value; 'all' shows every card again."""
    catalog = built_site("demo", tmp_path_factory).catalog
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    visible = "() => [...document.querySelectorAll('.cards .card')].filter(c => !c.hidden).map(c => c.dataset.crop)"
    assert sorted(page.evaluate(visible)) == sorted(e.crop for e in catalog)
    for select, attr in (("#filter-tissue", "tissue"), ("#filter-prep", "prep"),
                         ("#filter-region", "region_group")):
        values = sorted({getattr(e, attr) for e in catalog if getattr(e, attr)})
        for value in values:
            page.select_option(select, value)
            shown = sorted(page.evaluate(visible))
            assert shown == sorted(e.crop for e in catalog if getattr(e, attr) == value), (attr, value)
            assert 0 < len(shown) < len(catalog)
        page.select_option(select, "")
        assert len(page.evaluate(visible)) == len(catalog)
    # Crops without a region group have their own choice.
    ungrouped = sorted(e.crop for e in catalog if not e.region_group)
    if ungrouped:
        page.select_option("#filter-region", "(none)")
        assert sorted(page.evaluate(visible)) == ungrouped
        page.select_option("#filter-region", "")
    # Filters combine.
    page.select_option("#filter-tissue", "Liver")
    page.select_option("#filter-prep", "Chemical")
    assert sorted(page.evaluate(visible)) == sorted(
        e.crop for e in catalog if e.tissue == "Liver" and e.prep == "Chemical")
    assert page.watch.errors == []


def test_a_filter_offers_only_choices_that_leave_a_crop(server, page, tmp_path_factory):
    """With a tissue chosen, the region groups of other tissues are greyed out (Kidney and
    Neuropil together gave an empty gallery with "0 of 20 crops shown" and no hint); a
    combination that still comes out empty (set by a script, or restored on Back) says what to
    do."""
    catalog = built_site("demo", tmp_path_factory).catalog
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    options = ("() => Object.fromEntries([...document.querySelectorAll('#filter-region option')]"
               ".filter(o => o.value).map(o => [o.value, o.disabled]))")
    assert not any(page.evaluate(options).values())
    tissue = next(e.tissue for e in catalog if e.region_group)
    page.select_option("#filter-tissue", tissue)
    theirs = {e.region_group or "(none)" for e in catalog if e.tissue == tissue}
    assert page.evaluate(options) == {v: v not in theirs for v in page.evaluate(options)}
    assert any(page.evaluate(options).values())   # some region group is of another tissue
    # The tissue select itself still offers every tissue (each leaves crops under "all").
    assert not page.evaluate("() => [...document.querySelectorAll('#filter-tissue option')]"
                             ".some(o => o.disabled)")
    other = next(v for v, off in page.evaluate(options).items() if off)
    page.evaluate("v => { const s = document.querySelector('#filter-region'); s.value = v;"
                  " s.dispatchEvent(new Event('change')); }", other)
    assert page.locator("#filter-count").inner_text() == (
        f"0 of {len(catalog)} crops shown: no crop has all of these; set a filter back to all")
    assert page.watch.errors == []


def test_filters_still_hold_after_going_back_from_a_crop_page(server, page, tmp_path_factory):
    """The browser restores the selects' values on Back after the page's first filtering ran;
    the cards must follow the controls, not show all crops under 'Heart'."""
    catalog = built_site("demo", tmp_path_factory).catalog
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    page.select_option("#filter-tissue", "Heart")
    first = next(e.crop for e in catalog if e.tissue == "Heart")
    page.locator(f"#card-{first} h2 a").click()
    page.wait_for_url(f"**/crops/{first}.html")
    page.go_back(wait_until="load")
    visible = "() => [...document.querySelectorAll('.cards .card')].filter(c => !c.hidden).map(c => c.dataset.crop)"
    tissue = page.evaluate("() => document.querySelector('#filter-tissue').value")
    shown = sorted(page.evaluate(visible))
    wanted = sorted(e.crop for e in catalog if not tissue or e.tissue == tissue)
    assert shown == wanted, (tissue, shown)
    count = page.locator("#filter-count").inner_text()
    assert count == f"{len(wanted)} of {len(catalog)} crops shown"


def test_the_gallerys_choices_are_in_its_address(server, page, tmp_path_factory):
    """A filtered gallery can be sent as a link: the choices go into the address as they are
    made (a card's #anchor kept), an address with them opens the gallery filtered, 'all' takes
    a choice out again, and a value the gallery does not offer is ignored."""
    from urllib.parse import parse_qs, urlsplit

    catalog = built_site("demo", tmp_path_factory).catalog
    visible = "() => [...document.querySelectorAll('.cards .card')].filter(c => !c.hidden).map(c => c.dataset.crop)"
    first = catalog.entries[0]
    page.goto(f"{server}/demo/{REPO}/gallery.html#card-{first.crop}", wait_until="load")
    page.select_option("#filter-tissue", first.tissue)
    page.select_option("#filter-prep", first.prep)
    address = urlsplit(page.url)
    assert parse_qs(address.query) == {"tissue": [first.tissue], "prep": [first.prep]}
    assert address.fragment == f"card-{first.crop}"
    wanted = sorted(e.crop for e in catalog if e.tissue == first.tissue and e.prep == first.prep)
    assert 0 < len(wanted) < len(catalog)
    page.goto("about:blank")
    page.goto(f"{server}/demo/{REPO}/gallery.html?{address.query}", wait_until="load")
    assert sorted(page.evaluate(visible)) == wanted
    assert page.locator("#filter-count").inner_text() == (
        f"{len(wanted)} of {len(catalog)} crops shown")
    page.select_option("#filter-tissue", "")
    assert parse_qs(urlsplit(page.url).query) == {"prep": [first.prep]}
    page.goto(f"{server}/demo/{REPO}/gallery.html?tissue=Nowhere", wait_until="load")
    assert page.evaluate("() => document.querySelector('#filter-tissue').value") == ""
    assert len(page.evaluate(visible)) == len(catalog)
    assert page.watch.errors == []


def test_without_webgl_the_cards_show_still_images_and_say_why(server, page):
    """With no WebGL the viewer stayed an empty grey box after 'Show 3D'. Now each card keeps
    its poster as an image with one line saying why, and the channel buttons switch the image
    and its text alternative."""
    page.add_init_script("HTMLCanvasElement.prototype.getContext = () => null;")
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    n_cards = page.locator(".cards .card").count()
    assert page.locator("model-viewer").count() == 0
    assert page.locator("img.poster-only").count() == n_cards
    assert page.locator(".reveal:visible").count() == 0
    assert page.locator(".no-3d").first.inner_text().startswith("3D needs WebGL")
    card = page.locator(".cards .card").first
    card.locator(".channel[data-channel=gap]").click()
    still = card.locator("img.poster-only")
    assert still.get_attribute("src").endswith("gap.png")
    assert "coloured by" in still.get_attribute("alt") and "curvature" not in still.get_attribute("alt")
    assert page.watch.errors == []


def test_posters_load_as_their_cards_come_into_view(server, page):
    """All twenty posters (1.2 MB) used to load with the page, whatever was on screen."""
    posters = []
    page.on("request", lambda r: posters.append(r.url) if r.url.endswith(".png") and "/gallery/" in r.url else None)
    page.set_viewport_size({"width": 390, "height": 844})
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    page.wait_for_timeout(1000)
    n_cards = page.locator(".cards .card").count()
    early = len(set(posters))
    for k in range(n_cards):
        page.locator(".cards .card").nth(k).scroll_into_view_if_needed()
    page.wait_for_function("() => [...document.querySelectorAll('model-viewer')].every(v => v.getAttribute('poster'))")
    page.wait_for_timeout(500)
    print(f"\nposters fetched on load: {early} of {n_cards}; after scrolling: {len(set(posters))}")
    assert 0 < early < n_cards / 2
    assert len(set(posters)) == n_cards
    assert page.watch.errors == []


def test_hostile_catalog_text_never_runs(server, page):
    """The catalog's <script> is shown as text on the gallery and the crop page, never run."""
    for name in ("gallery.html", "crops/crop9003.html"):
        page.goto(f"{server}/demo/{REPO}/{name}", wait_until="load")
        assert page.evaluate("() => window.__pwned") is None
        texts = page.locator("#card-crop9003 .card-anatomy").all_inner_texts()
        assert HOSTILE in [t.strip() for t in texts]


def test_neuroglancer_mesh_source_follows_the_served_site(server, page):
    """Served over http, a link's site-hosted mesh source points at the site actually serving it."""
    import neuroglancer

    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    href = page.locator("#card-crop9001 a.ng-link").get_attribute("href")
    state = neuroglancer.parse_url(href)
    (source,) = [s.url for s in state.layers["cells"].source]
    assert source == f"precomputed://{server}/demo/{REPO}/neuroglancer/crop9001"



def test_pages_work_from_file_urls(page, tmp_path_factory):
    """Opened from file://, pages load without errors and the cards show their posters (3D needs
    http: browsers refuse ES modules from file://, so the viewer is not loaded there)."""
    site = built_site("demo", tmp_path_factory).site
    for name in ("index.html", "gallery.html", "crops/crop9001.html", "methods.html"):
        page.goto((site / name).as_uri(), wait_until="load")
        # Posters load lazily: bring each into view, as a reader scrolling the page does, and
        # wait for it there (scrolled past at once, a lazy image may never start, under load).
        for k in range(page.evaluate("() => document.images.length")):
            page.evaluate(f"() => document.images[{k}].scrollIntoView()")
            page.wait_for_function(f"() => document.images[{k}].complete")
        assert page.evaluate("() => [...document.images].filter(i => !i.naturalWidth).length") == 0
        assert page.watch.errors == [], f"{name}: {page.watch.errors}"
        if name.startswith("crops/"):
            assert page.locator("img.poster-only").count() == 1
            assert page.locator(".reveal:visible").count() == 0
        # Where a 3D view would have been offered, one note says why there are only stills.
        notes = page.locator(".file-note")
        if name in ("gallery.html",) or name.startswith("crops/"):
            assert notes.count() == 1 and "sitegen serve" in notes.inner_text()
        else:
            assert notes.count() == 0


AXE = (Path(__file__).resolve().parents[1] / ".cache" / "tools" / "axe-core" / "node_modules"
       / "axe-core" / "axe.min.js")
_AXE_RUN = """async () => (await axe.run(document, {resultTypes: ['violations']})).violations
  .map(v => `${v.impact} ${v.id}: ${v.help} (${v.nodes.length}): ` +
            v.nodes.slice(0, 3).map(n => n.target.join(' ')).join('; '))"""


def _axe(page) -> list[str]:
    """axe-core's violations on the page as it stands (its whole rule set: WCAG 2 A and AA and
    the best practices), one line each. axe-core comes from npm, into .cache/tools/axe-core,
    as scripts/test installs it."""
    if not AXE.is_file():
        missing_tool(f"axe-core is not installed ({AXE})")
    page.add_script_tag(path=str(AXE))
    return page.evaluate(_AXE_RUN)


def _one_crop_page(kind, tmp_path_factory) -> str:
    return sorted(p.name for p in (built_site(kind, tmp_path_factory).site / "crops").glob("*.html"))[0]


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_each_kind_of_page_passes_axe_on_a_laptop_and_a_phone(kind, server, page,
                                                               tmp_path_factory):
    """An automated accessibility audit (axe-core) of each kind of page, at 1280 and 375 px,
    finds nothing: names for every control and landmark, text contrast, alternative text,
    headings in order, tables with headers. The audit is live: a picture without alternative
    text and a button without a name put into the last page audited (a crop page) are found."""
    names = ["index.html", "methods.html", "results.html", "suite.html", "figures.html",
             "gallery.html", f"crops/{_one_crop_page(kind, tmp_path_factory)}"]
    found = {}
    for width in (1280, 375):
        page.set_viewport_size({"width": width, "height": 900})
        for name in names:
            page.goto(f"{server}/{kind}/{REPO}/{name}", wait_until="load")
            violations = _axe(page)
            if violations:
                found[f"{name} at {width} px"] = violations
    assert found == {}
    assert page.watch.errors == []
    page.evaluate("""() => document.querySelector('main').insertAdjacentHTML('beforeend',
        '<img src="data:image/gif;base64,R0lGODlhAQABAAAAACw="><button></button>')""")
    broken = " ".join(_axe(page))
    assert "image-alt" in broken and "button-name" in broken, broken


@pytest.mark.parametrize("kind", ["demo", "study"])
def test_a_dark_system_gets_dark_pages_that_pass_axe_and_print_light(kind, server, page,
                                                                      tmp_path_factory):
    """With the reader's system set dark (prefers-color-scheme), each kind of page is dark and
    axe finds nothing on it (its contrast rule reads the dark colours: the badges, the pressed
    channel, the provenance note, the search results' marks); the 3D views keep their light
    ground; printed, the page is dark ink on white again."""
    def luminance(css):
        r, g, b = [int(v) / 255 for v in css[css.index("(") + 1:css.index(")")].split(",")[:3]]
        return 0.2126 * r + 0.7152 * g + 0.0722 * b

    page.emulate_media(color_scheme="dark")
    names = ["index.html", "methods.html", "results.html", "suite.html", "figures.html",
             "gallery.html", f"crops/{_one_crop_page(kind, tmp_path_factory)}"]
    found = {}
    for name in names:
        page.goto(f"{server}/{kind}/{REPO}/{name}", wait_until="load")
        colours = page.evaluate("""() => [getComputedStyle(document.body).backgroundColor,
                                         getComputedStyle(document.body).color]""")
        assert luminance(colours[0]) < 0.1 < 0.8 < luminance(colours[1]), (name, colours)
        violations = _axe(page)
        if violations:
            found[name] = violations
    # The search box's results, open, with their marks.
    page.fill("#sitegen-search-input", "curvature")
    page.wait_for_selector("#sitegen-search-results mark")
    violations = _axe(page)
    if violations:
        found["search results"] = violations
    assert found == {}
    page.goto(f"{server}/{kind}/{REPO}/gallery.html", wait_until="load")
    ground = page.evaluate("""() => [...document.querySelectorAll(
        'model-viewer.viewer, img.viewer.poster-only, .no-mesh')].map(e =>
        getComputedStyle(e).backgroundColor)""")
    if kind == "demo":
        assert ground and all(luminance(c) > 0.9 for c in ground), ground
    page.emulate_media(media="print", color_scheme="dark")
    printed = page.evaluate("""() => [getComputedStyle(document.body).backgroundColor,
                                     getComputedStyle(document.body).color]""")
    assert luminance(printed[0]) > 0.9 and luminance(printed[1]) < 0.2, printed
    # The shadows that say a table has more to see, beside its label kept in view and at its
    # scrolling edge, are light on the dark ground: black ones did not show at all.
    page.emulate_media(media="screen", color_scheme="dark")
    page.goto(f"{server}/{kind}/{REPO}/results.html", wait_until="load")
    shadows = page.evaluate("""() => { const box = document.querySelector('.table-scroll');
        const cell = box.querySelector('tbody .key-first, tbody td:first-child');
        const colour = s => s.match(/rgba?\\([^)]*\\)/g);
        return [colour(getComputedStyle(cell).boxShadow)[0],
                colour(getComputedStyle(box).backgroundImage).slice(-4)]; }""")
    ground = luminance(page.evaluate("getComputedStyle(document.body).backgroundColor"))
    edge, scroll = shadows
    assert luminance(edge) > ground + 0.5, shadows
    assert any(luminance(c) > ground + 0.5 for c in scroll), shadows
    assert page.watch.errors == []


def _merged_table_styles(page) -> dict[str, list[str]]:
    """(display, position) of the merged row label and of the first key cell, in the first
    results table keyed by several columns."""
    return page.evaluate("""() => {
      const t = document.querySelector('.table-scroll.merged');
      const style = e => [getComputedStyle(e).display, getComputedStyle(e).position];
      return {label: style(t.querySelector('tbody .row-label')),
              key: style(t.querySelector('tbody .key-first'))};
    }""")


@pytest.mark.parametrize("kind, name", [
    *(("demo", n) for n in ("index", "methods", "results", "figures", "gallery")),
    ("study", "results"), ("study", "suite")])
def test_pages_fit_a_phone_screen(server, page, kind, name):
    """At a small phone's 360 px no page is wider than the screen: wide tables scroll inside
    their own box (the results tables keep their first column in view), figures shrink to fit,
    and a reference's long DOI or URL breaks (Methods was 383 px wide at 375), with the column
    definitions open as well. The study's Results marks its median gaps at the grid's floor,
    whose visually hidden words were laid out outside the table's scroll (629 px at 375)."""
    page.set_viewport_size({"width": 360, "height": 800})
    page.goto(f"{server}/{kind}/{REPO}/{name}.html", wait_until="load")
    width = page.evaluate("() => document.documentElement.scrollWidth")
    print(f"\n{name}: document {width} px wide at a 360 px viewport")
    assert width <= 360
    # So too with every disclosure open: a column's definition naming a function by its dotted
    # path (sitegen.analysis.curvature.robust_mean_curvature) was 360 px wide in a 342 px box.
    opened = page.evaluate("() => { const all = document.querySelectorAll('details');"
                           " all.forEach(d => { d.open = true; }); return all.length; }")
    width = page.evaluate("() => document.documentElement.scrollWidth")
    assert width <= 360, f"{width} px with {opened} disclosures open"
    if name == "results" and kind == "demo":
        # A table keyed by several columns shows their merged label instead, and keeps it in
        # view; the separate key columns are hidden (on a wide screen it is the other way).
        assert _merged_table_styles(page) == {"label": ["table-cell", "sticky"],
                                              "key": ["none", "sticky"]}
        # The label kept in view casts a shadow on what scrolls under it, so that a number cut
        # off beside it does not read as a column of its own.
        shadow = page.evaluate("""() => getComputedStyle(
            document.querySelector('.table-scroll.merged tbody .row-label')).boxShadow""")
        assert shadow not in ("", "none"), shadow
    if name == "index":
        # The headline table (the page's own Markdown), set tighter on a phone, fits a 390 px
        # screen but scrolls on a narrower one; its first column, tissue, is one key of two, so
        # it scrolls away with the rest instead of standing alone in view as "Cortex, Cortex"
        # (its prep gone), and covers no header.
        page.set_viewport_size({"width": 320, "height": 800})
        box = page.locator(".table-scroll.page-table").first
        assert box.get_attribute("aria-label") == "Table: Headline numbers"
        first = box.locator("tbody td").first
        before = first.bounding_box()["x"]
        box.evaluate("b => { b.scrollLeft = 80; }")
        scrolled = box.evaluate("b => b.scrollLeft")
        assert scrolled > 0, "the headline table fits: nothing to scroll"
        assert abs(first.bounding_box()["x"] - (before - scrolled)) < 1
    assert page.watch.errors == []


@pytest.mark.parametrize("width", [360, 375, 390])
def test_the_overviews_headline_table_fits_a_phone_whole(server, page, width):
    """The study's headline table, seven columns, is set tighter on a phone so that its g and
    bd-clip columns are on the screen rather than behind a sideways scroll: at 390 px, and (a
    reader's review) at 360 and 375 px, where the last digit of bd-clip was cut off by 6-21 px."""
    page.set_viewport_size({"width": width, "height": 844})
    page.goto(f"{server}/study/{REPO}/index.html", wait_until="load")
    box = page.locator(".table-scroll.page-table").first
    client, scroll = box.evaluate("b => [b.clientWidth, b.scrollWidth]")
    print(f"\nheadline table at {width} px: {scroll} px in a {client} px box")
    assert scroll <= client
    assert page.watch.errors == []


@pytest.mark.parametrize("width", [375, 1280])
def test_a_tall_tables_header_stays_in_view_as_its_rows_scroll(server, page, width):
    """The suite's statistics run to 110 rows (12,000 px on a phone): further down, a reader saw
    bare columns and could not tell delta from p from q. A table of more than TALL_TABLE_ROWS
    rows scrolls in a box no taller than the screen, its header row at the box's top however
    far its rows are scrolled; a short table is left as it was."""
    from sitegen.render.views import TALL_TABLE_ROWS

    page.set_viewport_size({"width": width, "height": 800})
    page.goto(f"{server}/study/{REPO}/suite.html", wait_until="load")
    boxes = page.locator(".table-scroll")
    tall = [boxes.nth(i) for i in range(boxes.count())
            if boxes.nth(i).evaluate("b => b.querySelectorAll('tbody tr').length")
            > TALL_TABLE_ROWS]
    assert tall
    for box in tall:
        assert "tall" in box.get_attribute("class")
        box.scroll_into_view_if_needed()
        height, inner = box.evaluate("b => [b.clientHeight, b.scrollHeight]")
        assert height <= 0.85 * 800 + 1 and inner > height   # its rows scroll inside it
        box.evaluate("b => { b.scrollTop = b.scrollHeight; }")
        page.wait_for_timeout(100)
        # The header's cells sit at the box's top edge, above the last rows now in view.
        top, header, last = box.evaluate("""b => [b.getBoundingClientRect().top,
            b.querySelector('thead th:last-child').getBoundingClientRect().top,
            b.querySelector('tbody tr:last-child').getBoundingClientRect().top]""")
        assert abs(header - top) <= 1 and last > header, (top, header, last)
        # And the header paints over the rows that scroll under it (an opaque background).
        assert box.evaluate("b => getComputedStyle(b.querySelector('thead th:last-child'))"
                            ".backgroundColor") not in ("rgba(0, 0, 0, 0)", "transparent")
    short = [boxes.nth(i) for i in range(boxes.count())
             if boxes.nth(i).evaluate("b => b.querySelectorAll('tbody tr').length")
             <= TALL_TABLE_ROWS]
    assert short and all("tall" not in b.get_attribute("class") for b in short)
    assert page.watch.errors == []


def test_no_results_table_scrolls_for_a_fraction_of_a_pixel_at_1024_px(server, page):
    """A browser with classic scrollbars shows a 15 px scrollbar under a table 1 px too wide:
    at 1024 px three of the study's results tables were 977 px in a 976 px box. A table may
    scroll there only where it is wider by more than rounding (the widest, by some 160 px)."""
    page.set_viewport_size({"width": 1024, "height": 800})
    page.goto(f"{server}/study/{REPO}/results.html", wait_until="load")
    over = page.evaluate("() => [...document.querySelectorAll('div.table-scroll')]"
                         ".map(b => b.scrollWidth - b.clientWidth).filter(d => d > 0)")
    print(f"\nresults tables wider than their box at 1024 px, by: {over}")
    assert all(d > 20 for d in over), over


@pytest.mark.parametrize("width", [375, 390])
def test_the_navigation_stays_on_one_line_on_a_phone(server, page, width):
    """On the commonest phone widths the study site's five links share one line: at the
    laptop's margins and spacing "Gallery" wrapped alone onto a second one at 390 px. The
    page's text starts where the header's does."""
    page.set_viewport_size({"width": width, "height": 800})
    page.goto(f"{server}/study/{REPO}/index.html", wait_until="load")
    links = page.evaluate("""() => [...document.querySelectorAll('nav li a')].map(a => {
        const r = a.getBoundingClientRect(); return [a.textContent, r.top, r.right]; })""")
    print(f"\nnavigation at {width} px: {links}")
    assert len(links) == 5 and len({round(top) for _, top, _ in links}) == 1, links
    assert max(right for _, _, right in links) <= width
    lefts = page.evaluate("""() => [document.querySelector('.site-title').getBoundingClientRect().left,
        document.querySelector('main h1').getBoundingClientRect().left]""")
    assert lefts[0] == lefts[1], lefts
    assert page.watch.errors == []


def test_the_methods_equations_fit_a_phone_screen(server, page):
    """At a phone's 360 px every display equation of Methods fits its box: the smoothing step
    was 356 px wide in a 342 px box at 390 px, its end hidden behind a sideways scroll."""
    page.set_viewport_size({"width": 360, "height": 800})
    page.goto(f"{server}/study/{REPO}/methods.html", wait_until="load")
    widths = page.evaluate("""() => [...document.querySelectorAll('div.equation')]
        .map(box => [box.scrollWidth, box.clientWidth])""")
    print(f"\nequations at 360 px (content, box): {widths}")
    assert len(widths) >= 3 and all(content <= box + 1 for content, box in widths), widths
    assert page.watch.errors == []


def test_the_methods_equations_sit_in_the_text_column_with_tight_bars(server, page):
    """On a wide screen a display equation is centred on the text it belongs to (it was
    centred on the 80rem page, to the right of the 48rem column), and an absolute value's bars
    touch what they enclose: an inner bar was spaced as an infix operator, "1 / | H|"."""
    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto(f"{server}/study/{REPO}/methods.html", wait_until="load")
    centres = page.evaluate("""() => [...document.querySelectorAll('div.equation')].map(box => {
        const m = box.querySelector('math').getBoundingClientRect();
        const p = box.previousElementSibling.getBoundingClientRect();
        return [(m.left + m.right) / 2, (p.left + p.right) / 2]; })""")
    assert len(centres) >= 3 and all(abs(m - p) < 2 for m, p in centres), centres
    # Every bar's gap to its neighbour on the enclosed side (the next element for an opening
    # bar, the previous one for a closing bar), in px, at a 16 px font: a relation's space
    # is 0.28 em, 4.5 px.
    gaps = page.evaluate("""() => [...document.querySelectorAll('main math mo')]
        .filter(mo => mo.textContent === '|').map(mo => {
          const row = [...mo.parentElement.children], at = row.indexOf(mo);
          const bars = row.filter(e => e.textContent === '|'), opening = bars.indexOf(mo) % 2 === 0;
          const other = row[opening ? at + 1 : at - 1], a = mo.getBoundingClientRect();
          const b = other.getBoundingClientRect();
          return opening ? b.left - a.right : a.left - b.right; })""")
    assert len(gaps) >= 4 and all(g < 1.5 for g in gaps), gaps


def test_gallery_fits_320_px_and_results_show_separate_keys_when_wide(server, page):
    """At 320 px (a small phone, or 400 % zoom of a 1280 px window, WCAG 1.4.10) the gallery's
    cards shrink to the screen; on a wide screen the results tables show their key columns,
    the first one kept in view, and not the merged label."""
    page.set_viewport_size({"width": 320, "height": 800})
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    assert page.evaluate("() => document.documentElement.scrollWidth") <= 320
    # A card's statistics wrap between statistics, never inside one: "bd-" and "clip 0.97"
    # on two lines read as two things. Every fragment of a statistic (its label, value and
    # unit) sits on one line: their boxes' bottoms agree.
    lines = page.evaluate("""() => [...document.querySelectorAll('.card-stats .stat')]
        .map(s => { const b = [...s.getClientRects()].map(r => r.bottom);
                    return [s.textContent, Math.max(...b) - Math.min(...b)]; })""")
    assert len(lines) >= 4 * 20 and all(spread < 4 for _, spread in lines), \
        [t for t, spread in lines if spread >= 4]
    wrapped = page.evaluate("""() => [...document.querySelectorAll('.card-stats')]
        .filter(p => p.getClientRects().length && p.getBoundingClientRect().height > 30).length""")
    assert wrapped > 0          # at 320 px the statistics do need more than one line
    # Each shown colour bar keeps its two end values on one line at the bar's ends, and its
    # label on one line of its own below them (squeezed between them it took three lines).
    bars = page.evaluate("""() => [...document.querySelectorAll('.colorbar:not([hidden])')]
        .filter(c => c.getClientRects().length).map(c => {
          const [lo, what, hi] = ['.lo', '.what', '.hi'].map(s => c.querySelector(s).getBoundingClientRect());
          const bar = c.querySelector('.bar').getBoundingClientRect();
          return {same: Math.abs(lo.top - hi.top) < 2, below: what.top >= lo.bottom - 1,
                  ends: Math.abs(lo.left - bar.left) < 2 && Math.abs(hi.right - bar.right) < 2}; })""")
    assert len(bars) >= 20 and all(b["same"] and b["below"] and b["ends"] for b in bars), bars[:3]
    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto(f"{server}/demo/{REPO}/results.html", wait_until="load")
    assert _merged_table_styles(page) == {"label": ["none", "sticky"],
                                          "key": ["table-cell", "sticky"]}
    # On a wide screen most boxes fit: they are no keyboard stop, and a box that still scrolls
    # is one (site.js follows each box's own overflow).
    stops = _scroll_stops(page)
    assert any(not scrolls for scrolls, _ in stops)
    assert all(scrolls == stop for scrolls, stop in stops), stops
    page.set_viewport_size({"width": 390, "height": 844})
    page.wait_for_timeout(300)
    narrow = _scroll_stops(page)
    assert sum(s for s, _ in narrow) > sum(s for s, _ in stops)   # narrower: more boxes scroll
    assert all(scrolls == stop for scrolls, stop in narrow), narrow
    assert page.watch.errors == []


def _scroll_stops(page) -> list[tuple[bool, bool]]:
    """(does the box scroll, is it a keyboard stop) for each scrolling box of the page."""
    return [tuple(x) for x in page.evaluate("""() => [...document.querySelectorAll(
        '.table-scroll[role=region], .figure-scroll[role=region], .equation[role=region]')]
        .filter(b => b.getClientRects().length)
        .map(b => [b.scrollWidth > b.clientWidth + 1 || b.scrollHeight > b.clientHeight + 1,
                   b.getAttribute('tabindex') === '0'])""")]


def test_each_card_has_one_keyboard_stop_per_action_and_targets_a_finger_can_hit(
        server, page, tmp_path_factory):
    """From a card's title the next Tab is Show 3D: model-viewer's own poster button, which does
    nothing without a model, is no stop of its own. A click on the poster shows the model all
    the same. The buttons are at least 24 x 24 px (WCAG 2.2, 2.5.8)."""
    crop = built_site("demo", tmp_path_factory).catalog.entries[0].crop
    _open_gallery(page, server)
    card = page.locator(f"#card-{crop}")
    card.scroll_into_view_if_needed()
    page.wait_for_function("c => { const v = document.querySelector(`#card-${c} model-viewer`);"
                           " const p = v.shadowRoot && v.shadowRoot.querySelector('#default-poster');"
                           " return p && p.tabIndex === -1; }", arg=crop)
    names = page.evaluate("() => [...document.querySelectorAll('model-viewer')].map(v =>"
                          " v.shadowRoot.querySelector('[role=region]').getAttribute('aria-label'))")
    assert len(set(names)) == len(names) > 1 and f"Live announcements, {crop}" in names
    card.locator(".card-title a").focus()
    page.keyboard.press("Tab")
    focused = page.evaluate("() => [document.activeElement.className,"
                            " document.activeElement.closest('.card').dataset.crop]")
    assert focused == ["reveal", crop]
    sizes = page.evaluate("c => [...document.querySelectorAll(`#card-${c} button`)]"
                          ".map(b => [b.getBoundingClientRect().width, b.getBoundingClientRect().height])",
                          arg=crop)
    assert sizes and all(w >= 24 and h >= 24 for w, h in sizes), sizes
    card.locator("model-viewer").click()
    page.wait_for_function("([c, n]) => (window.__loads[c] || 0) >= n", arg=[crop, 1])
    assert card.locator(".reveal").is_hidden()
    assert page.watch.errors == []


def test_every_keyboard_stop_of_a_card_shows_one_ring(server, page, tmp_path_factory):
    """Tabbing through a card, its title link, Show 3D, the channel buttons and the Neuroglancer
    link each show the same 3 px ring (the links and the filters had the browser's 1 px one)."""
    crop = built_site("demo", tmp_path_factory).catalog.entries[0].crop
    _open_gallery(page, server)
    card = page.locator(f"#card-{crop}")
    card.scroll_into_view_if_needed()
    rings = []
    for target in (page.locator(".filters select").first, card.locator(".card-title a"),
                   card.locator(".reveal"), card.locator(".channel").first,
                   card.locator("a.ng-link")):
        target.focus()
        page.keyboard.press("Shift+Tab")   # focused from the keyboard: :focus-visible applies
        page.keyboard.press("Tab")
        rings.append(page.evaluate("() => { const s = getComputedStyle(document.activeElement);"
                                   " return [document.activeElement.tagName, s.outlineStyle,"
                                   " s.outlineWidth]; }"))
    assert [r[1:] for r in rings] == [["solid", "3px"]] * len(rings), rings
    assert page.watch.errors == []


def test_a_focused_figure_link_shows_its_whole_ring(server, page):
    """A figure's image is a link inside a box that scrolls, which clips what is drawn outside
    it: its 3 px ring is drawn inside the image, so all four sides show. Measured on the pixels:
    each side's 3 px strip is the ring's dark ink (before, only a sliver of it showed)."""
    page.set_viewport_size({"width": 1280, "height": 900})
    page.goto(f"{server}/study/{REPO}/figures.html", wait_until="load")
    link = page.locator(".figure-scroll > a").first
    link.scroll_into_view_if_needed()
    page.wait_for_function("a => a.querySelector('img').complete", arg=link.element_handle())
    link.focus()
    page.keyboard.press("Shift+Tab")   # focused from the keyboard: :focus-visible applies
    page.keyboard.press("Tab")
    assert page.evaluate("() => document.activeElement.matches('.figure-scroll > a')")
    def sides():
        # Per side, the share of its length whose 3 px strip holds the ink (a side may sit on a
        # fraction of a pixel, and its outermost row is then a blend).
        ink = _png(link.screenshot()).max(axis=2) < 90   # var(--ink) #1a1a1a; paper is white
        return {"top": ink[:3].any(axis=0).mean(), "bottom": ink[-3:].any(axis=0).mean(),
                "left": ink[:, :3].any(axis=1).mean(), "right": ink[:, -3:].any(axis=1).mean()}

    focused = sides()
    print(f"\nshare of each side's 3 px strip holding the ring's ink: {focused}")
    assert all(share > 0.95 for share in focused.values()), focused
    page.mouse.click(1, 1)
    assert sides()["top"] < 0.5, "the ring stays after the focus has gone"


def test_forced_colours_keep_the_colour_bars_and_the_selected_channel(server, page):
    """With the system's forced colours (a contrast theme) a background is dropped: the colour
    bars and the selected channel's fill keep theirs, so the legend of the coloured model and
    which channel is on stay readable."""
    page.emulate_media(forced_colors="active")
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    card = page.locator(".card").first
    bar = card.locator(".colorbar:not([hidden]) .bar").first
    assert "gradient" in bar.evaluate("b => getComputedStyle(b).backgroundImage")
    fills = card.locator(".channel").evaluate_all(
        "bs => bs.map(b => [b.getAttribute('aria-pressed'), getComputedStyle(b).backgroundColor])")
    pressed = {fill for state, fill in fills if state == "true"}
    others = {fill for state, fill in fills if state == "false"}
    assert len(pressed) == 1 and others and not pressed & others, fills
    page.emulate_media(forced_colors="none")


def test_serve_reloads_open_pages_and_shows_a_failed_rebuild(page, tmp_path):
    """`sitegen serve` as an author uses it: an open page reloads by itself when an edit is
    rebuilt, shows a failed rebuild's error over the previous site, and reloads again, the
    banner gone, once the edit is fixed. (The store: eight crops of the published table, enough
    for every page, little to render.)"""
    import csv
    import dataclasses
    import time

    from site_demo import STUDY_CATALOG, STUDY_PER_CROP, site_config

    from sitegen.render.serve import serve

    results = tmp_path / "results"
    results.mkdir()
    with open(STUDY_PER_CROP, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    keep = ([r for r in rows if r["prep"] == "Chemical"][:4]
            + [r for r in rows if r["prep"] == "Rapid HPF"][:4])
    with open(results / "membrane_topology_per_crop.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(keep)
    crops = {r["crop"] for r in keep}
    with open(STUDY_CATALOG, newline="", encoding="utf-8") as fh:
        catalog_rows = [r for r in csv.DictReader(fh) if r["crop"] in crops]
    catalog = tmp_path / "crops.csv"
    with open(catalog, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(catalog_rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(catalog_rows)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    index = pages / "index.md"
    index.write_text("---\ntitle: Overview\n---\nFirst version.\n", encoding="utf-8")
    config = site_config(tmp_path)
    config = dataclasses.replace(config, paths=dataclasses.replace(
        config.paths, catalog=catalog, results=results, site=tmp_path / "site"))
    stop = threading.Event()
    ready: list[str] = []
    thread = threading.Thread(target=lambda: serve(config, 0, stop=stop, poll_s=0.2,
                                                   on_ready=ready.append), daemon=True)
    thread.start()
    try:
        end = time.monotonic() + 60
        while not ready and time.monotonic() < end:
            time.sleep(0.1)
        assert ready, "serve never came up"
        page.goto(ready[0] + "index.html", wait_until="load")
        assert "First version." in page.inner_text("main")
        page.evaluate("() => { window.__before = true; }")

        time.sleep(0.05)  # a distinct mtime even on coarse file systems
        index.write_text("---\ntitle: Overview\n---\nSecond version.\n", encoding="utf-8")
        page.wait_for_function("() => !window.__before && document.readyState === 'complete' "
                               "&& document.body.innerText.includes('Second version.')",
                               timeout=60_000)

        index.write_text("{{ undefined_name }}", encoding="utf-8")
        banner = page.wait_for_selector(".sitegen-serve-error", timeout=60_000)
        assert banner.get_attribute("role") == "alert"
        text = banner.inner_text()
        assert "the last rebuild failed; this is the previous site" in text
        assert "undefined_name" in text
        assert "Second version." in page.inner_text("main")  # the previous site, still up

        page.evaluate("() => { window.__before = true; }")
        index.write_text("---\ntitle: Overview\n---\nThird version.\n", encoding="utf-8")
        page.wait_for_function("() => !window.__before && document.readyState === 'complete' "
                               "&& document.body.innerText.includes('Third version.')",
                               timeout=60_000)
        assert page.query_selector(".sitegen-serve-error") is None
        assert page.watch.errors == [], page.watch.errors
        assert page.watch.failed == [], page.watch.failed
    finally:
        stop.set()
        thread.join(timeout=30)


def test_show_3d_from_the_keyboard_leaves_the_focus_on_the_model_and_the_arrows_turn_it(
        server, page, tmp_path_factory):
    """Keyboard users press Show 3D (whose accessible name starts with its visible label, WCAG
    2.5.3) and go on with the model: the focus is inside the viewer (not on the page body, as
    when the element itself was focused), and the arrow keys turn the camera."""
    crop = built_site("demo", tmp_path_factory).catalog.entries[0].crop
    # The keyboard alone fetches model-viewer: the focus on Show 3D is the sign of interest.
    _open_gallery(page, server, fetch_viewer=False)
    button = page.locator(f"#card-{crop} .reveal")
    button.scroll_into_view_if_needed()
    assert button.get_attribute("aria-label").startswith(button.inner_text().strip())
    button.focus()
    page.keyboard.press("Enter")
    page.wait_for_function("([c, n]) => (window.__loads[c] || 0) >= n", arg=[crop, 1])
    page.wait_for_function("() => document.activeElement.tagName === 'MODEL-VIEWER'"
                           " && document.activeElement.shadowRoot.activeElement !== null")
    viewer = page.locator(f"#card-{crop} model-viewer").element_handle()
    before = page.evaluate("v => v.getCameraOrbit().theta", viewer)
    for _ in range(4):
        page.keyboard.press("ArrowLeft")
    page.wait_for_function("([v, t]) => Math.abs(v.getCameraOrbit().theta - t) > 0.05",
                           arg=[viewer, before])
    assert page.watch.errors == []


@pytest.mark.parametrize("name", ["results", "suite"])
def test_printed_results_keep_every_column_and_the_definitions(server, page, name):
    """On paper nothing scrolls: printed at an A4 page's width (print media), no table of the
    study's Results or wider suite is wider than its box (so no column is cut off, as the
    outlier table's reason column and the per-tissue bd-clip were, and the suite's q and
    direction columns), the column definitions are shown though closed, and the navigation
    (the site's and the page's list of sections) is left out."""
    page.set_viewport_size({"width": 794, "height": 1123})  # A4 at 96 px per inch
    page.goto(f"{server}/study/{REPO}/{name}.html", wait_until="load")
    page.emulate_media(media="print")
    clipped = page.evaluate("""() => [...document.querySelectorAll('.table-scroll')]
        .filter(box => box.scrollWidth > box.clientWidth + 1)
        .map(box => box.getAttribute('aria-label') + ': ' + box.scrollWidth + ' > ' + box.clientWidth)""")
    assert clipped == []
    # A closed box is as tall as its summary line; one that shows its list is taller.
    shown = """() => [...document.querySelectorAll('details.definitions')].map(d =>
        d.getBoundingClientRect().height > d.querySelector('summary').getBoundingClientRect().height + 10)"""
    printed = page.evaluate(shown)
    assert printed and all(printed)
    assert page.evaluate("""() => [...document.querySelectorAll('nav')]
        .every(n => getComputedStyle(n).display === 'none')""")
    # On screen the same tables scroll, and the definitions stay closed until asked for.
    page.emulate_media(media="screen")
    assert page.evaluate("""() => [...document.querySelectorAll('.table-scroll')]
        .some(box => box.scrollWidth > box.clientWidth + 1)""")
    assert not any(page.evaluate(shown))


def test_a_printed_table_repeats_its_header_row_on_every_page(server, page, tmp_path):
    """The every-crop table of the study's Results runs over several printed pages; each page
    it goes on to starts with its column names again, as a printed table should (Chromium did
    not repeat a header that holds the sort buttons, and page 18 began with crop1135's row).
    Read back from the PDF the browser prints (pdftotext, as the LaTeX tests read theirs)."""
    page.goto(f"{server}/study/{REPO}/results.html", wait_until="load")
    pdf = tmp_path / "results.pdf"
    page.pdf(path=str(pdf), format="A4")
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], check=True,
                          capture_output=True, text=True).stdout
    printed = [p.strip().splitlines() for p in text.split("\f") if p.strip()]
    # The pages the table goes on to: those after its caption's that hold its rows.
    first = next(i for i, lines in enumerate(printed)
                 if any(x.startswith("One row per crop") for x in lines))
    row = re.compile(r"^crop\d+\s+(Cortex|Heart|Kidney|Liver)\b")
    later = []
    for lines in printed[first + 1:]:
        if not any(row.match(x) for x in lines):
            break
        later.append(lines[0])
    assert later, "the every-crop table fits one page: nothing to repeat"
    header = re.compile(r"^crop\s+tissue\s+prep\b")
    assert all(header.match(line) for line in later), later


@pytest.mark.parametrize("name", ["results", "suite"])
def test_the_study_tables_fit_a_1280_px_screen(server, page, name):
    """On a 1280 px screen no table of the study's Results or wider suite scrolls sideways (the
    suite's 15 columns were 33-116 px too wide, their last column out of view): a long key may
    break between words, while a short one ("Hepatocyte lateral", "Rapid HPF") keeps one line."""
    page.set_viewport_size({"width": 1280, "height": 800})
    page.goto(f"{server}/study/{REPO}/{name}.html", wait_until="load")
    wide = page.evaluate("""() => [...document.querySelectorAll('.table-scroll')]
        .filter(box => box.scrollWidth > box.clientWidth + 1)
        .map(box => (box.getAttribute('aria-label')
                     || document.getElementById(box.getAttribute('aria-labelledby')).textContent)
                    .slice(0, 60) + ': ' + box.scrollWidth + ' > ' + box.clientWidth)""")
    assert wide == []
    # The lines a key's text is set on: one box per line of its text.
    # A key's own text: not the every-crop table's line for a phone, hidden here.
    lines = page.evaluate("""() => [...document.querySelectorAll('tbody th.key')].map(k => {
        const r = document.createRange(); r.selectNodeContents(k);
        const tops = new Set([...r.getClientRects()].map(b => Math.round(b.top)));
        const own = k.cloneNode(true);
        own.querySelectorAll('.row-context').forEach(e => e.remove());
        return [own.textContent.trim(), tops.size]; })""")
    short = {text: n for text, n in lines if len(text) <= 24}
    assert short and all(n == 1 for n in short.values()), short


@pytest.mark.parametrize("width", [360, 1280])
def test_the_every_crop_table_says_a_crops_context_under_its_name_on_a_phone(
        server, page, width, tmp_path_factory):
    """On a phone the every-crop table's tissue, prep and region group are said under each
    crop's name, their own columns hidden, so that the crop's first number is in view beside it
    (it stood 385 px from the table's edge, past a 360 px screen's). A sort by the name still
    sorts by the name alone. On a laptop, and on paper at any width, the columns stand and the
    line under the name is not shown. Expected lines: the store's labels, joined here."""
    per_crop = built_site("study", tmp_path_factory).store.read_per_crop()
    labels = per_crop[["tissue", "prep", "region_group"]].fillna("").astype(str)
    expected = {str(crop): " · ".join(x for x in row if x)
                for crop, row in zip(per_crop["crop"], labels.itertuples(index=False))}
    page.set_viewport_size({"width": width, "height": 800})
    page.goto(f"{server}/study/{REPO}/results.html", wait_until="load")
    table = page.locator('table[data-store-table="per_crop"]')
    look = """t => {
        const shown = e => e !== null && getComputedStyle(e).display !== 'none';
        const box = t.parentElement.getBoundingClientRect();
        return {lines: [...t.tBodies[0].rows].map(r => [r.dataset.key,
                    shown(r.querySelector('.row-context'))
                    ? r.querySelector('.row-context').textContent : null]),
                columns: [...t.tHead.rows[0].cells].filter(shown).map(c => c.textContent.trim()),
                number: t.querySelector('tbody td.num').getBoundingClientRect().right - box.left,
                box: box.width}; }"""
    seen = table.evaluate(look)
    print(f"\n{width} px: first number ends {seen['number']:.0f} px into a "
          f"{seen['box']:.0f} px box; columns {seen['columns'][:5]}")
    if width == 360:
        assert dict(seen["lines"]) == expected
        assert not {"tissue", "prep", "region group"} & set(seen["columns"])
        assert seen["number"] <= seen["box"]
        # The name sorts by itself, not with the line under it: two crops renamed here
        # "zz" and "zz_a" sort in that order ("zzCortex · ..." came after "zz_aCortex · ...",
        # "_" sorting before letters), after every "crop...".
        first, second = list(expected)[:2]
        table.evaluate("""(t, names) => names.forEach(([key, name]) =>
            t.querySelector(`tr[data-key="${key}"] th.key-first a`).textContent = name)""",
                       [[first, "zz"], [second, "zz_a"]])
        table.get_by_role("columnheader", name="crop", exact=True).locator("button").click()
        keys = table.locator("tbody tr").evaluate_all("rows => rows.map(r => r.dataset.key)")
        assert keys == sorted(set(expected) - {first, second}) + [first, second]
    else:
        assert all(line is None for _, line in seen["lines"])
        assert seen["columns"][:4] == ["crop", "tissue", "prep", "region group"]
    page.emulate_media(media="print")
    page.set_viewport_size({"width": 360, "height": 800})
    printed = table.evaluate(look)
    assert all(line is None for _, line in printed["lines"])
    assert printed["columns"][:4] == ["crop", "tissue", "prep", "region group"]
    assert page.watch.errors == []


@pytest.mark.parametrize("name", ["methods", "results", "suite"])
def test_long_pages_list_their_sections(server, page, name):
    """Methods, Results and the wider suite open with a list of their sections, a navigation
    landmark whose links are the page's own h2 headings, in order, each with its h3 subsections
    listed under it ("Consilience" and the suite's two scopes were not listed once)."""
    page.goto(f"{server}/study/{REPO}/{name}.html", wait_until="load")
    toc = page.locator("nav.toc")
    assert toc.count() == 1 and toc.get_attribute("aria-label") == "On this page"
    top = toc.locator(":scope > ul > li > a").evaluate_all(
        "as => as.map(a => a.getAttribute('href'))")
    headings = page.locator("main h2[id]").evaluate_all("hs => hs.map(h => '#' + h.id)")
    assert top == headings and len(top) >= (4 if name == "suite" else 5)
    nested = toc.locator("a").evaluate_all("as => as.map(a => [a.getAttribute('href'), "
                                           "a.closest('ul').closest('li') === null ? 2 : 3])")
    sections = page.locator("main h2[id], main h3[id]").evaluate_all(
        "hs => hs.map(h => ['#' + h.id, Number(h.tagName[1])])")
    assert nested == sections
    if name == "results":
        assert ["#shares", 3] in nested and ["#suite", 2] in nested
    if name == "suite":
        assert [h for h, _ in nested] == ["#native", "#matched", "#consilience", "#per-crop"]


def test_a_figure_on_a_phone_says_it_scrolls(server, page):
    """At 390 px a figure keeps its legible size and scrolls in its own box, which its caption
    says; on a wide screen the hint is not shown and the figure fits."""
    page.set_viewport_size({"width": 390, "height": 844})
    page.goto(f"{server}/study/{REPO}/figures.html", wait_until="load")
    box = page.locator(".figure-scroll").first
    assert box.evaluate("b => b.scrollWidth > b.clientWidth")
    assert page.locator(".narrow-hint").first.is_visible()
    # Each figure is drawn at the size it was made for (its width attribute, where its 7 pt
    # labels are 9.3 px), not shrunk: at a fixed 36rem the widest one's labels were 5-6 px.
    scales = page.locator("figure.plot img").evaluate_all(
        "imgs => imgs.map(i => i.getBoundingClientRect().width / Number(i.getAttribute('width')))")
    assert len(scales) == 5 and all(abs(s - 1) < 0.01 for s in scales), scales
    # A keyboard scrolls it too: each box is a labelled stop of its own (as a crop page's
    # histogram box was; the figures' boxes were not), and an arrow key moves it.
    labels = page.locator(".figure-scroll").evaluate_all(
        "bs => bs.map(b => [b.tabIndex, b.getAttribute('role'), b.getAttribute('aria-label')])")
    titles = page.locator("figure.plot figcaption strong").evaluate_all(
        "ss => ss.map(s => s.textContent.replace(/\\.$/, ''))")
    assert labels == [[0, "region", t] for t in titles], labels
    box.focus()
    page.keyboard.press("ArrowRight")
    assert wait_for(lambda: box.evaluate("b => b.scrollLeft > 0"), 5.0)
    page.set_viewport_size({"width": 1280, "height": 900})
    assert not page.locator(".narrow-hint").first.is_visible()
    assert box.evaluate("b => b.scrollWidth <= b.clientWidth + 1")
    # So does a crop page's histogram figure.
    page.set_viewport_size({"width": 390, "height": 844})
    page.goto(f"{server}/demo/{REPO}/crops/crop9001.html", wait_until="load")
    box = page.locator(".figure-scroll").first
    box.scroll_into_view_if_needed()
    assert box.evaluate("b => b.scrollWidth > b.clientWidth")
    assert page.locator("figure .narrow-hint").first.is_visible()


def test_printing_opens_the_definitions_and_closes_them_after(server, page):
    """For a browser without print rules for <details>, the page's script opens the closed
    column definitions before printing and closes them after (those a reader opened stay)."""
    page.goto(f"{server}/study/{REPO}/results.html", wait_until="load")
    page.evaluate("() => { document.querySelector('details.definitions').open = true; }")
    state = "() => [...document.querySelectorAll('details.definitions')].map(d => d.open)"
    before = page.evaluate(state)
    assert before[0] and not any(before[1:])
    page.evaluate("() => window.dispatchEvent(new Event('beforeprint'))")
    assert all(page.evaluate(state))
    page.evaluate("() => window.dispatchEvent(new Event('afterprint'))")
    assert page.evaluate(state) == before


def test_a_results_table_sorts_by_the_column_clicked_and_back(server, page, tmp_path_factory):
    """Clicking a column's name sorts the rows by it, numbers by value with n/a last either
    way, a second click reverses them, and ties keep the page's order; the header says which
    way (aria-sort). The expected orders are the store's values sorted here; the demo holds
    crops without a gap (n/a) and tied g values. The name is a button, so the keyboard
    reaches it; a table of fewer than three rows gets none."""
    demo = built_site("demo", tmp_path_factory)
    per_crop = demo.store.read_per_crop()
    page.goto(f"{server}/demo/{REPO}/results.html", wait_until="load")
    table = page.locator('table[data-store-table="per_crop"]')
    keys = lambda: table.locator("tbody tr").evaluate_all("rows => rows.map(r => r.dataset.key)")  # noqa: E731
    written = list(per_crop["crop"].astype(str))
    assert keys() == written
    header = table.get_by_role("columnheader", name="g median (nm)", exact=True)
    gap = dict(zip(written, per_crop["gap_p50_nm"].astype(float)))
    shown = {c: float(fmt(g, "gap")) if math.isfinite(g) else None for c, g in gap.items()}
    assert any(v is None for v in shown.values()) and len(set(shown.values())) < len(shown)
    position = {c: i for i, c in enumerate(written)}

    def expected(sign):
        have = sorted((c for c in written if shown[c] is not None),
                      key=lambda c: (sign * shown[c], position[c]))
        return have + [c for c in written if shown[c] is None]

    header.locator("button").click()
    assert header.get_attribute("aria-sort") == "ascending"
    assert keys() == expected(1)
    header.locator("button").press("Enter")
    assert header.get_attribute("aria-sort") == "descending"
    assert keys() == expected(-1)
    # Another column takes over; a text column sorts alphabetically.
    tissue = table.get_by_role("columnheader", name="tissue", exact=True)
    tissue.locator("button").click()
    assert header.get_attribute("aria-sort") is None
    order = keys()
    assert [per_crop.set_index("crop").loc[c, "tissue"] for c in order] == \
        sorted(per_crop["tissue"].astype(str))
    small = page.evaluate("""() => [...document.querySelectorAll('.table-block table.results')]
        .filter(t => t.tBodies[0].rows.length < 3).map(t => t.querySelectorAll('button.sort').length)""")
    assert small and all(n == 0 for n in small)
    assert page.watch.errors == []


# Added after a mutation review of the session's changes (see the commit).
# Kill j4 (the focused box's guard dropped) and j6 (the overflow tolerance widened to 40 px).
def test_a_focused_box_that_stops_scrolling_stays_a_keyboard_stop(server, page):
    """site.js drops the tab stop of a box that fits, but not of the box that has the focus:
    a reader who tabbed into a wide table and then widened the window is not left on an
    element that is no longer in the Tab order (kills j4, the activeElement guard dropped)."""
    page.goto(f"{server}/demo/{REPO}/results.html", wait_until="load")
    page.wait_for_timeout(300)
    select = """() => [...document.querySelectorAll('.table-scroll[role=region]')]
        .map((b, i) => [i, b.scrollWidth > b.clientWidth + 1]).filter(x => !x[1]).map(x => x[0])"""
    fits_wide = page.evaluate(select)
    assert fits_wide, "no box fits at 1280 px"
    page.set_viewport_size({"width": 390, "height": 844})
    page.wait_for_timeout(300)
    chosen = page.evaluate("""(fits) => {
        const boxes = [...document.querySelectorAll('.table-scroll[role=region]')];
        const i = fits.find(k => boxes[k].scrollWidth > boxes[k].clientWidth + 1
                                 && boxes[k].getAttribute('tabindex') === '0');
        if (i === undefined) return -1;
        boxes[i].focus();
        return document.activeElement === boxes[i] ? i : -2;
    }""", fits_wide)
    assert chosen >= 0, chosen
    page.set_viewport_size({"width": 1280, "height": 900})
    page.wait_for_timeout(300)
    state = page.evaluate("""(i) => {
        const boxes = [...document.querySelectorAll('.table-scroll[role=region]')];
        const b = boxes[i];
        return [b.scrollWidth > b.clientWidth + 1, b.getAttribute('tabindex'),
                document.activeElement === b,
                boxes.filter((x, k) => k !== i && x.scrollWidth <= x.clientWidth + 1)
                     .every(x => x.getAttribute('tabindex') === null)];
    }""", chosen)
    assert state == [False, "0", True, True], state
    assert page.watch.errors == []


def test_a_box_that_overflows_by_a_few_pixels_is_a_keyboard_stop(server, page):
    """A box whose content is ten pixels wider than the box scrolls, and is a stop: the
    tolerance is one pixel (sub-pixel rounding), not a width a reader could miss (kills j6)."""
    page.goto(f"{server}/demo/{REPO}/results.html", wait_until="load")
    page.wait_for_timeout(300)
    i = page.evaluate("""() => {
        const boxes = [...document.querySelectorAll('.table-scroll[role=region]')];
        const i = boxes.findIndex(b => b.getClientRects().length && b.scrollWidth <= b.clientWidth
                                       && b.getAttribute('tabindex') === null);
        if (i < 0) return i;
        const wide = document.createElement('div');
        wide.style.width = (boxes[i].clientWidth + 10) + 'px';
        wide.style.height = '1px';
        boxes[i].appendChild(wide);
        window.dispatchEvent(new Event('resize'));
        return i;
    }""")
    assert i >= 0, "no box fits at 1280 px"
    page.wait_for_timeout(200)
    state = page.evaluate("""(i) => {
        const b = document.querySelectorAll('.table-scroll[role=region]')[i];
        return [b.scrollWidth - b.clientWidth, b.getAttribute('tabindex')];
    }""", i)
    assert 9 <= state[0] <= 11 and state[1] == "0", state
    assert page.watch.errors == []


# --------------------------------------------------------------------------------------------
# The site search (templates/static/site.js over static/search-index.js)


def _results(page) -> list[list[str]]:
    """The search results shown: (href as written, title) each."""
    return page.evaluate("""() => [...document.querySelectorAll('#sitegen-search-results li a')]
        .map(a => [a.getAttribute('href'), a.querySelector('.search-title').textContent])""")


def test_search_finds_a_crop_and_a_methods_section_and_goes_there(server, page):
    """From any page, "/" puts the focus in the search box; a crop's name lists its page first,
    and Enter opens it; from that crop page (one folder down) "contact gap" lists the Methods
    section on the gap, and its link lands on that section; the arrow keys walk the results and
    Escape closes them. The index is loaded on first use only."""
    page.goto(f"{server}/study/{REPO}/results.html", wait_until="load")
    assert page.evaluate("() => window.sitegenSearchIndex") is None   # not loaded with the page
    page.keyboard.press("/")
    assert page.evaluate("() => document.activeElement.id") == "sitegen-search-input"
    page.keyboard.type("crop1033")
    page.wait_for_selector("#sitegen-search-results li")
    found = _results(page)
    assert found[0] == ["./crops/crop1033.html", "crop1033: Cortex, Chemical"], found
    page.keyboard.press("Enter")
    page.wait_for_url(f"**/study/{REPO}/crops/crop1033.html")
    page.fill("#sitegen-search-input", "contact gap")
    page.wait_for_selector("#sitegen-search-results li")
    found = _results(page)
    hrefs = [href for href, _ in found]
    assert "../methods.html#sec-6-contact-gap-g" in hrefs[:3], found
    page.keyboard.press("ArrowDown")
    assert page.evaluate("() => document.activeElement.getAttribute('href')") == hrefs[0]
    page.keyboard.press("ArrowDown")
    assert page.evaluate("() => document.activeElement.getAttribute('href')") == hrefs[1]
    page.keyboard.press("ArrowUp")
    page.keyboard.press("ArrowUp")
    assert page.evaluate("() => document.activeElement.id") == "sitegen-search-input"
    # Escape from a result closes the results and takes the focus back to the box, which does
    # not open them again.
    page.keyboard.press("ArrowDown")
    page.keyboard.press("Escape")
    assert page.locator("#sitegen-search-results").is_hidden()
    assert page.evaluate("() => document.activeElement.id") == "sitegen-search-input"
    # Tab past the box's results closes them too.
    page.fill("#sitegen-search-input", "contact gap")
    page.wait_for_selector("#sitegen-search-results li")
    page.locator("main a").first.focus()
    assert page.locator("#sitegen-search-results").is_hidden()
    page.fill("#sitegen-search-input", "contact gap")
    page.locator("#sitegen-search-results a", has_text="6. Contact gap g").first.click()
    page.wait_for_url(f"**/study/{REPO}/methods.html#sec-6-contact-gap-g")
    assert page.locator("#sec-6-contact-gap-g").count() == 1
    # A new page loads the index anew: the box says so until it has, then answers.
    page.fill("#sitegen-search-input", "zzzqqq")
    page.wait_for_function("""() => document.getElementById('sitegen-search-count').textContent
        .startsWith('Nothing on this site matches')""")
    assert page.watch.errors == [] and page.watch.failed == [] and page.watch.outside == []


def test_search_matches_every_word_whatever_the_case_and_marks_them(server, page):
    """A result holds every word of the query, found without regard to case; the words are
    marked in its snippet; a page's own heading outranks a passing mention (Liver HPF crops
    first for "liver hpf", and each of them is one). A snippet shows every word: where no
    stretch short enough holds them all, a piece around each (the Overview says "hpf" early
    and "Liver" in a later note, and showed "hpf" alone)."""
    page.goto(f"{server}/study/{REPO}/index.html", wait_until="load")
    page.fill("#sitegen-search-input", "LIVER hpf")
    page.wait_for_selector("#sitegen-search-results li")
    found = _results(page)
    crops = [title for href, title in found if "/crops/" in href]
    assert crops and all(t.endswith("Liver, Rapid HPF") for t in crops), found
    assert found[0][1].endswith("Liver, Rapid HPF"), found
    marks = page.evaluate("""() => [...document.querySelectorAll('#sitegen-search-results li')]
        .map(li => [...li.querySelectorAll('mark')].map(m => m.textContent.toLowerCase()))""")
    text = page.evaluate("""() => [...document.querySelectorAll('#sitegen-search-results li')]
        .map(li => li.textContent.toLowerCase())""")
    assert all("liver" in t and "hpf" in t for t in text), text
    assert any(m for m in marks), marks
    assert all(set(m) <= {"liver", "hpf"} for m in marks), marks


def test_a_result_clicked_in_a_browser_that_does_not_focus_links_still_opens(server, page):
    """Safari and iOS do not focus a link on a click: the box loses the focus to no element,
    and results that closed then were gone from under the pointer before the click landed.
    Emulated here: the mouse-down takes the focus from the box and gives it to nothing."""
    page.goto(f"{server}/study/{REPO}/index.html", wait_until="load")
    page.fill("#sitegen-search-input", "crop1033")
    page.wait_for_selector("#sitegen-search-results li")
    page.evaluate("""() => document.querySelectorAll('#sitegen-search-results a').forEach(a =>
        a.addEventListener('mousedown', e => { e.preventDefault(); document.activeElement.blur(); }))""")
    page.locator("#sitegen-search-results a").first.click()
    page.wait_for_url(f"**/study/{REPO}/crops/crop1033.html")
    assert page.watch.errors == []


def test_search_marks_the_words_where_they_are_in_text_whose_folding_changes_its_length(
        server, page):
    """Folding a text for the search can change its length (an accent written as a character
    of its own goes; a Hangul syllable becomes three letters): the snippet still marks the very
    words searched for, in the text as written."""
    page.goto(f"{server}/demo/{REPO}/index.html", wait_until="load")
    page.evaluate("""() => { window.sitegenSearchIndex = [
        {u: "a.html", p: "A", h: "", t: "Le\u0301tude du 한국 gap entre les membranes, et curvature"}];
      const s = document.createElement('script'); s.src = 'data:text/javascript,0';
      document.documentElement.dataset.searchIndex = s.src; }""")
    page.fill("#sitegen-search-input", "gap membranes etude")
    page.wait_for_selector("#sitegen-search-results li")
    marks = page.evaluate("""() => [...document.querySelectorAll('#sitegen-search-results mark')]
        .map(m => m.textContent)""")
    assert marks == ["e\u0301tude", "gap", "membranes"], marks
    assert page.watch.errors == []


def test_search_shows_catalog_text_as_text_and_works_from_file_urls(page, tmp_path_factory):
    """Opened from file:// (where a browser fetches no JSON) the index still loads and the links
    still work; the hostile catalog text, found by a word of it, is shown as text and never
    runs."""
    site = built_site("demo", tmp_path_factory).site
    page.goto((site / "methods.html").as_uri(), wait_until="load")
    page.fill("#sitegen-search-input", "pwned")
    page.wait_for_selector("#sitegen-search-results li")
    found = _results(page)
    assert found[0][0] == "./crops/crop9003.html", found
    assert page.evaluate("() => window.__pwned") is None
    assert "<script>window.__pwned" in page.inner_text("#sitegen-search-results li")
    page.keyboard.press("Enter")
    page.wait_for_url("**/crops/crop9003.html")
    assert page.evaluate("() => window.__pwned") is None
    assert page.watch.errors == []


@pytest.mark.parametrize("width", [360, 1280])
def test_search_results_fit_the_screen_and_pass_axe(server, page, width):
    """The open results lie inside the screen, the page does not widen, and the page with them
    open passes the automated accessibility audit."""
    page.set_viewport_size({"width": width, "height": 800})
    page.goto(f"{server}/demo/{REPO}/gallery.html", wait_until="load")
    page.fill("#sitegen-search-input", "gap")
    page.wait_for_selector("#sitegen-search-results li")
    box = page.locator("#sitegen-search-results").bounding_box()
    assert box["x"] >= 0 and box["x"] + box["width"] <= width, box
    assert page.evaluate("() => document.documentElement.scrollWidth") <= width
    assert _axe(page) == []
    assert page.watch.errors == []


def test_a_long_table_keeps_the_rows_holding_every_word_typed(server, page, tmp_path_factory):
    """A results table of 20 rows or more gets a row filter (the wider suite's per-region-group
    table holds 110 rows on the study): the rows kept are those whose names and text cells hold
    every word, case aside, counted here from the downloadable table; a live line says how many;
    clearing it shows every row again; on paper every row is printed; a short table gets none."""
    import pandas as pd

    from sitegen.suite_stats import display_label

    study = built_site("study", tmp_path_factory)
    table = pd.read_csv(study.site / "tables" / "suite_stats_native.csv")
    table = table[table["group_type"] == "region_group"]
    text = (table["column"].map(display_label) + " " + table["group_value"] + " "
            + table["direction"]).str.lower()
    expected = int((text.str.contains("voronoi") & text.str.contains("bile")).sum())
    assert 0 < expected < len(table)
    page.goto(f"{server}/study/{REPO}/suite.html", wait_until="load")
    block = page.locator("#table-suite_stats_native-region_group")
    rows = block.locator("tbody tr:visible")
    assert rows.count() == len(table)
    box = block.get_by_label("Show the rows with")
    box.fill("Voronoi  BILE")
    assert rows.count() == expected
    assert block.locator(".filter-count").text_content() == f"{expected} of {len(table)} rows"
    assert block.locator(".filter-count").get_attribute("role") == "status"
    page.emulate_media(media="print")
    assert rows.count() == len(table)
    page.emulate_media(media="screen")
    box.fill("voronoi nowhere")
    assert rows.count() == 0
    assert block.locator(".filter-count").text_content() == (
        f"no row holds every word ({len(table)} rows)")
    box.fill("")
    assert rows.count() == len(table) and block.locator(".filter-count").text_content() == ""
    # The tables of fewer rows (the consilience table here) have no filter.
    small = page.locator("#table-consilience")
    assert small.locator("tbody tr").count() < 20 and small.locator(".table-filter").count() == 0
    assert page.watch.errors == []


def test_a_pages_admonitions_and_footnotes_pass_axe_light_and_dark(page, tmp_path):
    """A project page written as MkDocs pages are (a "!!! note" and a "!!! warning" admonition, a
    [^1] footnote) renders them as boxed asides and a footnote list whose links go both ways,
    and axe finds nothing on it, with the system light or dark."""
    from site_demo import ROOT, make_study_store, site_config

    from sitegen.catalog import load_catalog
    from sitegen.render.site import render_site

    store = make_study_store(tmp_path / "results", with_geometry=False)
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "notes.md").write_text(
        "---\ntitle: Notes\n---\nThe gap is sampled on the ECS side.[^tie] Its floor is one "
        "voxel.[^floor]\n\n"
        "[^floor]: The working grid's.\n\n"
        '!!! note "Reading the gap"\n    One working voxel is the floor of the grid.\n\n'
        "!!! warning\n    Imported rows carry no meshes.\n\n"
        "```toml\n[site]\nnav = [\"index\", \"results\", \"methods\", \"figures\", "
        "\"gallery\", \"notes\", \"suite\"]   # a line longer than the column, to scroll\n```\n\n"
        "[^tie]: The tie rule of the study.\n", encoding="utf-8")
    render_site(site_config(tmp_path), store, load_catalog(ROOT / "content" / "crops_study.csv"),
                tmp_path / "site")
    # Served over http, as the other sites here are (axe reads the style sheets by request).
    httpd = _Server(("127.0.0.1", 0),
                    functools.partial(_Quiet, directory=str(tmp_path / "site")))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        _check_notes_page(page, f"http://127.0.0.1:{httpd.server_address[1]}/notes.html")
    finally:
        httpd.shutdown()
        httpd.server_close()


def _check_notes_page(page, url):
    for scheme in ("light", "dark"):
        page.emulate_media(color_scheme=scheme)
        page.goto(url, wait_until="load")
        titles = page.locator(".admonition .admonition-title").all_inner_texts()
        assert titles == ["Reading the gap", "Warning"]
        # A warning is told apart from a note by its colour, not only its title.
        borders = page.evaluate("""() => [...document.querySelectorAll('.admonition')]
            .map(a => getComputedStyle(a).borderLeftColor)""")
        assert borders[0] != borders[1]
        assert _axe(page) == [], scheme
    # Footnotes are numbered in the order the text cites them, whatever order they are written.
    assert page.locator("a.footnote-ref").all_inner_texts() == ["1", "2"]
    assert page.locator(".footnote li").evaluate_all("lis => lis.map(li => li.id)") == [
        "fn:tie", "fn:floor"]
    page.locator("a.footnote-ref").first.click()
    assert page.evaluate("location.hash") == "#fn:tie"
    page.locator("a.footnote-backref").first.click()
    assert page.evaluate("location.hash") == "#fnref:tie"
    # The fenced code is kept as written, and its long line scrolls, not the page.
    code = page.locator("main pre code")
    assert code.get_attribute("class") == "language-toml" and "nav = [" in code.inner_text()
    assert page.evaluate("""() => { const pre = document.querySelector('main pre');
        return pre.scrollWidth > pre.clientWidth
               && document.documentElement.scrollWidth <= window.innerWidth; }""")
    assert page.watch.errors == [] and page.watch.outside == []
