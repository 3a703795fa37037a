"""Unit tests of the site's small modules: links, MathML, GLB colours and budget, Neuroglancer."""

from __future__ import annotations

import json
from pathlib import Path
import math

import neuroglancer
import numpy as np
import pandas as pd
import pygltflib
import pytest
from matplotlib import colormaps

from sitegen.render import glb
from sitegen.render import neuroglancer as ng
from sitegen.render.mathml import restore_math, stash_math, to_mathml
from sitegen.render.urls import relative_url, site_path


# --- relative_url: table-tested like MkDocs's get_relative_url --------------------------------

@pytest.mark.parametrize("from_page, to_path, expected", [
    ("index.html", "index.html", "index.html"),
    ("index.html", "methods.html", "methods.html"),
    ("index.html", "crops/crop1.html", "crops/crop1.html"),
    ("crops/crop1.html", "index.html", "../index.html"),
    ("crops/crop1.html", "crops/crop2.html", "crop2.html"),
    ("crops/crop1.html", "gallery/crop1/curvature.glb", "../gallery/crop1/curvature.glb"),
    ("a/b/c.html", "a/x/y.png", "../x/y.png"),
    ("index.html", "./", "./"),
    ("crops/crop1.html", "./", "../"),
    ("index.html", "vendor/", "vendor/"),
    ("crops/crop1.html", "gallery.html#card-crop1", "../gallery.html#card-crop1"),
    ("methods.html", "#ref-3", "#ref-3"),
])
def test_relative_url_table(from_page, to_path, expected):
    assert relative_url(from_page, to_path) == expected


def test_site_path_refuses_to_leave_the_site():
    with pytest.raises(ValueError, match="inside the site root"):
        site_path("../outside.html")
    with pytest.raises(ValueError, match="inside the site root"):
        relative_url("index.html", "/abs/path.html")


# --- MathML ----------------------------------------------------------------------------------

def test_math_is_converted_and_protected_from_markdown():
    text, found = stash_math(r"inline \(a_i\) and $$ H_i = \frac{x_1}{2 A_i} $$ end")
    assert "_" not in text  # Markdown never sees the TeX's underscores
    html = restore_math(f"<p>{text}</p>", found)
    assert html.count("<math") == 2 and 'display="block"' in html
    assert "<mfrac>" in html and "$$" not in html


@pytest.mark.parametrize("tex, bars", [
    (r"R = 1/\lvert H \rvert", 2), (r"|H| = 1/(2r)", 2), (r"\lVert v \rVert", 2),
    (r"\lvert H_i \rvert", 2)])
def test_absolute_value_bars_are_fences_without_operator_space(tex, bars):
    """latex2mathml writes a bar as a plain <mo>, which a browser spaces as an infix operator
    wherever it is not first or last in its row ("1 / | H|", "|H | ="): each bar is given no
    space of its own, and no other operator is touched."""
    import re

    html = to_mathml(tex)
    found = re.findall(r"<mo([^>]*)>(&#x0007C;|&#x02016;)</mo>", html)
    assert len(found) == bars and all('lspace="0em" rspace="0em"' in a for a, _ in found), html
    assert all("lspace" not in a for a in re.findall(r"<mo([^>]*)>(?!&#x0007C;|&#x02016;)", html))


def test_bad_tex_fails_loudly():
    with pytest.raises(ValueError, match="cannot convert TeX"):
        to_mathml(r"\frac{1}{")


# --- GLB colours -----------------------------------------------------------------------------

def test_srgb_to_linear_known_points():
    # The transfer function's fixed points and its published mid-grey (0.5 sRGB = 0.214 linear).
    out = glb.srgb_to_linear(np.array([0.0, 0.04045, 0.5, 1.0]))
    assert out[0] == 0.0 and out[3] == 1.0
    assert out[1] == pytest.approx(0.04045 / 12.92)
    assert out[2] == pytest.approx(((0.5 + 0.055) / 1.055) ** 2.4)
    assert 0.21 < out[2] < 0.22


def _sphere(n=2000):
    import trimesh
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=400.0)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_glb_holds_linear_colours_and_an_unlit_double_sided_material():
    v, f = _sphere()
    values = v[:, 0] / 400.0 * 0.01          # H from -0.01 to 0.01 across the sphere
    style = glb.CHANNELS["curvature"]
    srgb = glb.channel_colors(values, style, -0.01, 0.01)
    data = glb.glb_bytes(v, f, srgb)
    gltf = pygltflib.GLTF2.load_from_bytes(data)
    assert "KHR_materials_unlit" in gltf.extensionsUsed
    material = gltf.materials[gltf.meshes[0].primitives[0].material]
    assert "KHR_materials_unlit" in material.extensions and material.doubleSided
    assert material.pbrMetallicRoughness.baseColorFactor == [1.0, 1.0, 1.0, 1.0]
    accessor = gltf.accessors[gltf.meshes[0].primitives[0].attributes.COLOR_0]
    assert accessor.normalized and accessor.componentType == pygltflib.UNSIGNED_BYTE
    view = gltf.bufferViews[accessor.bufferView]
    blob = gltf.binary_blob()
    rgba = np.frombuffer(blob[view.byteOffset + (accessor.byteOffset or 0):][:accessor.count * 4],
                         np.uint8).reshape(-1, 4)
    # Stored = round(255 * linear(sRGB of RdBu_r)): within half a step of the exact conversion,
    # and measurably darker than the sRGB value where the colour is not black or white.
    expected = glb.srgb_to_linear(srgb) * 255
    assert np.abs(rgba[:, :3] - expected).max() <= 0.5 + 1e-9
    mid = (srgb > 0.2) & (srgb < 0.8)
    assert (rgba[:, :3][mid] < srgb[mid] * 255 - 10).all()


def test_dropped_values_are_neutral_grey_and_range_is_checked():
    style = glb.CHANNELS["gap"]
    rgb = glb.channel_colors(np.array([np.nan, 10.0, 100.0]), style, 10.0, 100.0)
    assert tuple(rgb[0]) == glb.NEUTRAL_SRGB
    assert np.allclose(rgb[1], colormaps["viridis"](0.0)[:3])
    assert np.allclose(rgb[2], colormaps["viridis"](1.0)[:3])
    with pytest.raises(ValueError, match="Invalid colour range"):
        glb.channel_colors(np.zeros(2), style, 5.0, 5.0)


def test_glb_frame_reverses_winding_so_normals_stay_outward():
    import trimesh
    v, f = _sphere()
    xyz, tri = glb.to_gltf_frame(v, f)
    mesh = trimesh.Trimesh(xyz, tri, process=False)
    centre_to_face = mesh.triangles_center - mesh.centroid
    assert (np.einsum("ij,ij->i", mesh.face_normals, centre_to_face) > 0).all()


@pytest.mark.parametrize("budget", [200, 1000, 5000])
def test_decimation_meets_the_budget_and_keeps_the_shape(budget):
    v, f = _sphere()
    values = {"curvature": np.full(len(v), 1 / 400.0), "gap": np.where(v[:, 0] > 0, np.nan, 5.0)}
    nv, nf, nvals = glb.decimate(v, f, values, max_faces=budget)
    assert len(nf) <= budget
    # Coarse enough is not too coarse. The cluster cell grows by 1.1 per step, so one step past
    # the budget removes about 1.1^2 = 1.21x of the faces of an evenly meshed surface; on this
    # small sphere vertex clustering lands 1.15-1.31x under (measured at these budgets), and
    # 1.5 leaves room for that unevenness.
    assert len(nf) >= budget / 1.5 or len(f) <= budget
    # Cluster means of points on a sphere lie inside it, by at most a few percent at this budget.
    r = np.linalg.norm(nv, axis=1)
    assert (r <= 400.0 + 1e-6).all() and r.min() > 400.0 * 0.9
    assert np.allclose(nvals["curvature"], 1 / 400.0)
    assert np.isnan(nvals["gap"]).any() and np.isfinite(nvals["gap"]).any()


def test_decimation_clusters_as_lexicographic_row_uniqueness_does():
    """The clustering labels cells by one integer key per row; it must order and merge exactly as
    np.unique over the (z, y, x) rows does, including rows of negative cells, and fall back to
    it where the keys would overflow."""
    rng = np.random.default_rng(5)
    rows = rng.integers(-40, 40, size=(5000, 3))
    want = np.unique(rows, axis=0, return_inverse=True, return_index=True, return_counts=True)
    got = glb._unique_rows(rows, return_inverse=True, return_index=True, return_counts=True)
    for a, b in zip(want[1:], got[1:]):
        np.testing.assert_array_equal(np.ravel(a), np.ravel(b))
    wide = np.array([[0, 0, 0], [2**30, 2**30, 2**30], [5, -5, 5], [5, -5, 5]])
    assert glb._rows_as_keys(wide) is None
    unique, first = glb._unique_rows(wide, return_index=True)
    np.testing.assert_array_equal(unique, np.unique(wide, axis=0))
    np.testing.assert_array_equal(first, [0, 2, 1])


# --- Neuroglancer ----------------------------------------------------------------------------

def test_bucket_link_layers_sources_and_position():
    source = ("s3://janelia-cosem-datasets/jrc_mus-liver-3/jrc_mus-liver-3.zarr/recon-1/labels/"
              "groundtruth/crop1044")
    geometry = ng.crop_geometry({"source": {"voxel_size_nm": [16, 16, 16],
                                            "translation_nm": [108, 208, 308],
                                            "shape": [10, 20, 30], "cell_ids": [3, 1, 2]}})
    url = ng.crop_link(dataset="jrc_mus-liver-3", source=source, geometry=geometry)
    state = neuroglancer.parse_url(url)
    assert list(state.dimensions.names) == ["z", "y", "x"]
    # Neuroglancer stores coordinate spaces in SI units: 1 nm is (1e-9, "m").
    assert list(state.dimensions.units) == ["m"] * 3
    assert list(state.dimensions.scales) == pytest.approx([1e-9] * 3)
    assert [layer.name for layer in state.layers] == ["em", "ecs", "cells"]
    assert state.layers["em"].type == "image"
    assert state.layers["em"].source[0].url == (
        "zarr://s3://janelia-cosem-datasets/jrc_mus-liver-3/jrc_mus-liver-3.zarr/recon-1/em/fibsem-uint8")
    assert state.layers["ecs"].source[0].url == f"zarr://{source}/ecs"
    assert state.layers["cells"].source[0].url == f"zarr://{source}/cell"
    assert sorted(int(s) for s in state.layers["cells"].segments) == [1, 2, 3]
    # Centre = corner + extent / 2; corner = translation - voxel / 2.
    expected = [108 - 8 + 10 * 8, 208 - 8 + 20 * 8, 308 - 8 + 30 * 8]
    assert list(state.position) == pytest.approx(expected)


def test_phantom_link_points_at_the_sites_meshes_only(tmp_path):
    geometry = ng.crop_geometry(None)
    url = ng.crop_link(dataset="phantom_x", source="phantom:sphere?radius_nm=400", geometry=geometry,
                       mesh_url="http://127.0.0.1:8000/neuroglancer/crop1", mesh_ids=(7,))
    state = neuroglancer.parse_url(url)
    assert [layer.name for layer in state.layers] == ["cells"]
    assert [s.url for s in state.layers["cells"].source] == [
        "precomputed://http://127.0.0.1:8000/neuroglancer/crop1"]
    assert [int(s) for s in state.layers["cells"].segments] == [7]
    assert state.position is None or len(state.position) == 0  # no geometry known: none invented


def test_a_crop_served_over_http_links_its_own_labels_without_an_em(tmp_path):
    source = "http://127.0.0.1:8765/ds/ds.zarr/recon-1/labels/groundtruth/crop3/"
    url = ng.crop_link(dataset="ds", source=source, geometry=ng.crop_geometry(None),
                       mesh_url="http://127.0.0.1:8000/neuroglancer/crop3", mesh_ids=(4,))
    state = neuroglancer.parse_url(url)
    assert [layer.name for layer in state.layers] == ["ecs", "cells"]
    assert state.layers["ecs"].source[0].url == f"zarr://{source.rstrip('/')}/ecs"
    assert [s.url for s in state.layers["cells"].source] == [
        f"zarr://{source.rstrip('/')}/cell", "precomputed://http://127.0.0.1:8000/neuroglancer/crop3"]
    local = ng.crop_link(dataset="ds", source=str(tmp_path / "crop3"), geometry=ng.crop_geometry(None))
    assert [layer.name for layer in neuroglancer.parse_url(local).layers] == []


def test_precomputed_mesh_round_trip(tmp_path):
    v, f = _sphere()
    ng.write_precomputed_meshes(tmp_path, {5: (v, f)})
    assert json.loads((tmp_path / "info").read_text()) == {"@type": "neuroglancer_legacy_mesh"}
    assert json.loads((tmp_path / "5:0").read_text()) == {"fragments": ["5.frag"]}
    xyz, tri = ng.read_legacy_fragment(tmp_path / "5.frag")
    assert np.allclose(xyz, v[:, ::-1], atol=1e-3)       # float32, nm, x y z
    assert np.array_equal(tri, f[:, ::-1])


def test_crop_geometry_rejects_malformed_triples():
    """Each malformed field is named (the gallery adds the manifest and the crop)."""
    with pytest.raises(ValueError, match=r"^voxel_size_nm: expected 3 values \(z, y, x\), got "
                                         r"\[8, 8\]$"):
        ng.crop_geometry({"voxel_size_nm": [8, 8]})
    with pytest.raises(ValueError, match=r"^shape: expected 3 numbers \(z, y, x\), got 'abc'$"):
        ng.crop_geometry({"shape": "abc"})
    with pytest.raises(ValueError, match=r"^cell_ids: expected a list of whole numbers, got "
                                         r"\[1, 'x'\]$"):
        ng.crop_geometry({"cell_ids": [1, "x"]})
    # What raises a TypeError inside (a number where a list belongs, a null) is named too.
    with pytest.raises(ValueError, match=r"^shape: expected 3 numbers \(z, y, x\), got 5$"):
        ng.crop_geometry({"shape": 5})
    with pytest.raises(ValueError, match=r"^voxel_size_nm: expected 3 numbers"):
        ng.crop_geometry({"voxel_size_nm": [8, None, 8]})
    with pytest.raises(ValueError, match=r"^cell_ids: expected a list of whole numbers"):
        ng.crop_geometry({"cell_ids": [1, None]})
    with pytest.raises(ValueError, match=r"^translation_nm: expected 3 values"):
        ng.crop_geometry({"translation_nm": [1, 2], "voxel_size_nm": [8, 8, 8]})
    assert ng.crop_geometry({}).centre_nm is None
    assert math.isclose(ng.crop_geometry({"offset_nm": [0, 0, 0], "voxel_size_nm": [2, 2, 2],
                                          "shape": [4, 4, 4]}).centre_nm[0], 4.0)


def test_a_crop_without_any_kept_gap_has_no_gap_colour_range():
    """bd-clip 1 (every gap vertex boundary-uncertain): the store keeps its default gap range
    [0, 120] nm, but no vertex is coloured by it, so the card's range is n/a (NaN), while a crop
    with kept gaps uses its adaptive range and one without the adaptive columns (the published
    table) falls back to p10..p90."""
    from sitegen.render.gallery import channel_range

    none_kept = {"gap_clim_lo_nm": 0.0, "gap_clim_hi_nm": 120.0, "gap_p10_nm": float("nan"),
                 "gap_p50_nm": float("nan"), "gap_p90_nm": float("nan")}
    lo, hi, *_ = channel_range(none_kept, "gap")
    assert math.isnan(lo) and math.isnan(hi)
    kept = dict(none_kept, gap_p10_nm=16.0, gap_p50_nm=22.6, gap_p90_nm=48.0)
    assert channel_range(kept, "gap")[:2] == (0.0, 120.0)
    published = {"gap_p10_nm": 16.0, "gap_p50_nm": 22.6, "gap_p90_nm": 48.0}
    assert channel_range(published, "gap")[:2] == (16.0, 48.0)


def test_channel_colours_follow_specs_conventions():
    """SPEC section 3: curvature and protrusion on RdBu_r (red = convex / outward, blue = concave
    / inward), gap on viridis (dark violet = tight, yellow = wide). Checked on the colours
    themselves, not on the colormap's name."""
    for name in ("curvature", "protrusion"):
        neg, mid, pos = glb.channel_colors(np.array([-1.0, 0.0, 1.0]), glb.CHANNELS[name], -1.0, 1.0)
        # RdBu_r's ends are a dark red and a dark blue.
        assert pos[0] > 0.35 and pos[0] > 2 * pos[2] and pos[1] < 0.1, (name, pos)  # red
        assert neg[2] > 0.3 and neg[2] > 2 * neg[1] > 0 and neg[0] < 0.1, (name, neg)  # blue
        assert min(mid) > 0.9  # near white at zero
    low, high = glb.channel_colors(np.array([0.0, 1.0]), glb.CHANNELS["gap"], 0.0, 1.0)
    assert low[2] > low[1] and max(low) < 0.4          # dark violet
    assert high[0] > 0.9 and high[1] > 0.85 and high[2] < 0.2  # yellow


def test_the_delta_matrix_is_warm_where_chemical_is_higher(tmp_path):
    """SPEC section 2: the Cliff's-delta matrix is warm where Chemical is higher. One group, |H|
    at +0.9 and |d| at -0.9: the left cell is red, the right blue (pixels of the saved PNG)."""
    import pandas as pd
    from PIL import Image

    from sitegen.render.figures import _delta_matrix

    effects = pd.DataFrame([
        {"tissue": "Liver", "region_group": "A", "metric": m, "cliffs_delta": delta,
         "n_chem": 4, "n_hpf": 4, "score95_lo": delta - 0.3, "score95_hi": min(delta + 0.3, 1.0),
         "ci95_lo": delta - 0.2, "ci95_hi": min(delta + 0.2, 1.0)}
        for m, delta in (("H", 0.9), ("d", -0.9))])
    figure = _delta_matrix(effects, tmp_path)
    rgb = np.asarray(Image.open(tmp_path / "cliffs_delta.png").convert("RGB"), dtype=int)
    red = (rgb[..., 0] > 90) & (rgb[..., 0] - rgb[..., 2] > 60) & (rgb[..., 1] < 80)
    blue = (rgb[..., 2] > 90) & (rgb[..., 2] - rgb[..., 0] > 60) & (rgb[..., 0] < 80)
    assert red.sum() > 500 and blue.sum() > 500
    # The matrix cells (not the colour bar at the right, which holds both): red left of blue.
    cells = slice(0, int(rgb.shape[1] * 0.6))
    ys, xs_red = np.nonzero(red[:, cells])
    _, xs_blue = np.nonzero(blue[:, cells])
    assert xs_red.mean() < xs_blue.mean()
    assert "red means Chemical higher" in figure.alt


def test_render_cache_keys_entries_and_prunes(tmp_path):
    import os

    from sitegen.render.cache import RenderCache, cache_key

    a = np.arange(6.0).reshape(2, 3)
    code = [glb.__file__]
    key = cache_key("poster", a, "label", code=code)
    assert key == cache_key("poster", a.copy(), "label", code=code)       # same inputs, same key
    assert key != cache_key("poster", a + 1e-12, "label", code=code)      # any value
    assert key != cache_key("poster", a.reshape(3, 2), "label", code=code)  # the shape
    assert key != cache_key("poster", a.astype(np.float32), "label", code=code)  # the dtype
    assert key != cache_key("poster", a, "other", code=code)
    assert key != cache_key("histograms", a, "label", code=code)
    # By default the key covers every module of sitegen.render and the labels' sources.
    from sitegen.render.cache import drawing_code as default_code

    names = {Path(f).name for f in default_code()}
    assert {"figures.py", "posters.py", "glb.py", "format.py", "stats.py", "suite_stats.py"} <= names
    drawing_code = tmp_path / "draw.py"
    drawing_code.write_text("x = 1\n")
    before = cache_key("poster", a, code=[str(drawing_code)])
    other_code = tmp_path / "draw2.py"
    other_code.write_text("x = 2\n")
    assert cache_key("poster", a, code=[str(other_code)]) != before         # the drawing code

    cache = RenderCache(tmp_path / "cache")
    assert cache.get(key, ["p.png"]) is None
    cache.put(key, {"p.png": b"png", "p.svg": b"svg"})
    assert cache.get(key, ["p.png", "p.svg"]) == {"p.png": b"png", "p.svg": b"svg"}
    assert cache.get(key, ["p.png", "missing.svg"]) is None                 # partial: a miss
    assert (cache.hits, cache.misses) == (1, 2)
    assert not (tmp_path / "cache" / key).exists()  # ... and not kept: it is written whole
    cache.put(key, {"p.png": b"png", "p.svg": b"svg"})
    old = 1_000_000_000
    os.utime(tmp_path / "cache" / key, (old, old))
    assert cache.prune() == 1 and cache.get(key, ["p.png"]) is None
    assert RenderCache(None).get(key, ["p.png"]) is None                    # no folder, no cache


def test_render_cache_touches_only_its_own_folders_and_drops_damaged_entries(tmp_path):
    """Its prune once removed any folder older than 30 days in whatever folder it was given; a
    damaged entry (a file cut short) was served as it was."""
    import os

    import matplotlib

    from sitegen.render.cache import RenderCache, cache_key

    mine = tmp_path / "notes" / "drafts"
    mine.mkdir(parents=True)
    (mine / "chapter1.tex").write_text("important")
    key = cache_key("poster", np.zeros(3))
    cache = RenderCache(tmp_path)
    cache.put(key, {"poster.png": b"\x89PNG data"})
    old = 1_000_000_000
    for folder in (tmp_path / "notes", mine, tmp_path / key):
        os.utime(folder, (old, old))
    assert cache.prune() == 1
    assert (mine / "chapter1.tex").read_text() == "important"
    # A damaged file: a miss, the entry removed, and the next put writes it whole again.
    cache.put(key, {"poster.png": b"\x89PNG data"})
    (tmp_path / key / "poster.png").write_bytes(b"\x89PN")
    assert cache.get(key, ["poster.png"]) is None and not (tmp_path / key).exists()
    cache.put(key, {"poster.png": b"\x89PNG data"})
    assert cache.get(key, ["poster.png"]) == {"poster.png": b"\x89PNG data"}
    # matplotlib's settings are part of the key (a matplotlibrc changes every drawing).
    with matplotlib.rc_context({"axes.facecolor": "yellow"}):
        assert cache_key("poster", np.zeros(3)) != key


def test_every_drawn_image_is_keyed_on_everything_it_is_drawn_from(tmp_path):
    """A cache key that misses an input serves a stale image. Each drawing is made twice into one
    cache, the second time with one input changed: the second must be drawn anew (a miss), and
    once more with nothing changed it must come from the cache (a hit). The inputs: a poster's
    colours (its mesh alike), each channel of a crop's histograms, and each table of the figure
    set."""
    from sitegen.render import figures as figs
    from sitegen.render.cache import RenderCache
    from sitegen.render.gallery import _cached_poster

    cache = RenderCache(tmp_path / "cache")
    v, f = _sphere()
    grey = np.full((len(v), 3), 0.5)
    first = _cached_poster(cache, v, f, grey)
    assert _cached_poster(cache, v, f, grey * 0.5) != first and cache.misses == 2
    assert _cached_poster(cache, v, f, grey) == first and cache.hits == 1

    rng = np.random.default_rng(2)
    values = {"curvature": rng.normal(0.01, 0.003, 500), "protrusion": rng.normal(0, 3, 500),
              "gap": rng.uniform(16, 80, 500)}
    cache = RenderCache(tmp_path / "cache-h")
    figs.crop_histograms(values, tmp_path / "h", "c1", cache=cache)
    for name in values:
        changed = dict(values, **{name: values[name] * 1.5})
        figs.crop_histograms(changed, tmp_path / "h", "c1", cache=cache)
    assert (cache.misses, cache.hits) == (4, 0)
    figs.crop_histograms(values, tmp_path / "h", "c1", cache=cache)
    assert cache.hits == 1

    from site_demo import make_study_store

    store = make_study_store(tmp_path / "results")
    per_crop, tables = store.read_per_crop(), {n: store.read_table(n) for n in store.list_tables()}
    suite = {"native": tables["suite_stats_native"]}
    parts = {"per_crop": per_crop, "region_matched": tables["region_matched"],
             "effect_sizes": tables["effect_sizes"], "suite": suite}
    cache = RenderCache(tmp_path / "cache-f")

    def draw(p):
        figs.render_figures(p["per_crop"], p["region_matched"], p["effect_sizes"],
                            tmp_path / "f", suite_stats=p["suite"], cache=cache)

    draw(parts)
    misses = cache.misses
    for name in ("per_crop", "region_matched", "effect_sizes"):
        changed = parts[name].copy()
        floats = [c for c in changed.columns if changed[c].dtype.kind == "f"]
        changed[floats] = changed[floats] * 1.001  # every bound with its value: still drawable
        before = cache.misses
        draw(dict(parts, **{name: changed}))
        assert cache.misses > before, name
    changed_suite = tables["suite_stats_native"].copy()
    floats = [c for c in changed_suite.columns if changed_suite[c].dtype.kind == "f"]
    changed_suite[floats] = changed_suite[floats] * 1.001
    before = cache.misses
    draw(dict(parts, suite={"native": changed_suite}))
    assert cache.misses > before and misses >= 1
    hits = cache.hits
    draw(parts)
    assert cache.hits > hits


def test_the_cache_key_follows_the_drawing_codes_content_and_matplotlib(tmp_path, monkeypatch):
    """Edited in place (the same path), the drawing code makes new keys once read again (the
    digest is read once per process, so the test clears it); so does another matplotlib."""
    import matplotlib

    from sitegen.render import cache as cache_mod

    code = tmp_path / "draw.py"
    code.write_text("x = 1\n")
    a = np.zeros(3)
    before = cache_mod.cache_key("poster", a, code=[str(code)])
    code.write_text("x = 2\n")
    cache_mod._code_digest.cache_clear()
    assert cache_mod.cache_key("poster", a, code=[str(code)]) != before
    again = cache_mod.cache_key("poster", a, code=[str(code)])
    monkeypatch.setattr(matplotlib, "__version__", "0.0.1")
    assert cache_mod.cache_key("poster", a, code=[str(code)]) != again
    # The labels the figures print come from the schema, stats and suite statistics.
    names = {Path(f).name for f in cache_mod.drawing_code()}
    assert {"schema.py", "stats.py", "suite_stats.py"} <= names


def test_the_cache_keeps_what_is_used_and_prunes_by_days(tmp_path):
    """An entry read recently is kept however old it was written; an entry unused for two days is
    kept by a 30-day prune; a staging folder of an interrupted write is pruned with the old; an
    entry folder without its digests is replaced by the next put."""
    import os

    from sitegen.render.cache import RenderCache, cache_key

    cache = RenderCache(tmp_path)
    used, idle, recent = (cache_key("poster", np.full(3, i)) for i in range(3))
    for key in (used, idle, recent):
        cache.put(key, {"p.png": key.encode()})
    old, two_days = 1_000_000_000, os.path.getmtime(tmp_path / recent) - 2 * 86400
    for key in (used, idle):
        os.utime(tmp_path / key, (old, old))
    os.utime(tmp_path / recent, (two_days, two_days))
    staging = tmp_path / f".{idle}.x1y2"
    staging.mkdir()
    os.utime(staging, (old, old))
    assert cache.get(used, ["p.png"]) == {"p.png": used.encode()}  # read: used again
    assert cache.prune() == 2  # idle and the staging folder
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([used, recent])
    broken = cache_key("poster", np.full(3, 9))
    (tmp_path / broken).mkdir()
    (tmp_path / broken / "p.png").write_bytes(b"half")
    cache.put(broken, {"p.png": b"whole"})
    assert cache.get(broken, ["p.png"]) == {"p.png": b"whole"}


# --- the render cache of the gallery's meshes (a review's mutations of its key survived) ----------

def _icosphere_arrays():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=400.0)
    v = np.asarray(m.vertices)
    return {"vertices": v, "faces": np.asarray(m.faces), "curvature": v[:, 0] / 4e4,
            "protrusion": v[:, 1] / 100.0, "gap": 16.0 + np.abs(v[:, 2]) / 10.0}


_MESH_ROW = {"abs_curvature_p90_nm-1": 0.008, "abs_deviation_p90_nm": 3.0, "gap_p50_nm": 40.0,
             "gap_clim_lo_nm": 16.0, "gap_clim_hi_nm": 80.0, "voxel_nm": 16.0}


def test_a_changed_input_is_never_served_from_the_mesh_cache(tmp_path):
    """Each channel mesh from the cache is the one a fresh decimation draws: after a hit, and
    after a change of any input it is drawn from (an array, a colour range, the face budget)."""
    from sitegen.render.cache import RenderCache
    from sitegen.render.gallery import _cached_channel_meshes, channel_meshes

    def same(a, b):
        return a.keys() == b.keys() and all(
            a[n].glb == b[n].glb and np.array_equal(a[n].colours, b[n].colours) for n in a)

    cache = RenderCache(tmp_path / "cache")
    arrays = _icosphere_arrays()
    first = _cached_channel_meshes(cache, arrays, _MESH_ROW, 4000)
    assert same(first, channel_meshes(arrays, _MESH_ROW, face_budget=4000))
    assert any((tmp_path / "cache").rglob("*.glb"))                      # it was stored ...
    assert same(_cached_channel_meshes(cache, arrays, _MESH_ROW, 4000), first)   # ... and read
    for changed_arrays, row, budget in [
            (dict(arrays, gap=arrays["gap"] + 5.0), _MESH_ROW, 4000),
            (arrays, dict(_MESH_ROW, gap_clim_hi_nm=120.0), 4000),
            (arrays, dict(_MESH_ROW, **{"abs_curvature_p90_nm-1": 0.02}), 4000),
            (arrays, _MESH_ROW, 500)]:
        assert same(_cached_channel_meshes(cache, changed_arrays, row, budget),
                    channel_meshes(changed_arrays, row, face_budget=budget))


def test_the_no_value_grey_stands_apart_from_every_colour_of_the_maps_and_the_legend_shows_it():
    """The grey of a dropped vertex is, among the mid greys (sRGB 0.45 to 0.75: a darker one
    reads as shadow on the lit surface), the one farthest from both colour maps (scanned in
    steps of 0.01), and at least 25 CIE76 Delta E from every colour of each (about ten times a
    just-noticeable difference; the former 0.72 grey came within 16 of RdBu_r's pale blue).
    The legend's swatch (site.css) is the same colour."""
    import re

    from skimage.color import rgb2lab

    from conftest import ROOT

    maps = {name: rgb2lab(colormaps[name](np.linspace(0, 1, 1024))[:, :3][None])[0]
            for name in {style.cmap for style in glb.CHANNELS.values()}}

    def nearest(grey: float) -> float:
        lab = rgb2lab(np.full((1, 1, 3), grey))[0, 0]
        return min(float(np.min(np.linalg.norm(m - lab, axis=1))) for m in maps.values())

    assert glb.NEUTRAL_SRGB[0] == glb.NEUTRAL_SRGB[1] == glb.NEUTRAL_SRGB[2]
    scanned = {g: nearest(g) for g in np.round(np.arange(0.45, 0.751, 0.01), 2)}
    best = max(scanned, key=scanned.get)
    assert abs(best - glb.NEUTRAL_SRGB[0]) <= 0.02 and nearest(glb.NEUTRAL_SRGB[0]) >= 25
    css = (ROOT / "templates" / "static" / "site.css").read_text()
    swatch = re.search(r"\.legend-note \.swatch \{[^}]*background: #([0-9a-f]{6})", css).group(1)
    assert swatch == "{0:02x}{0:02x}{0:02x}".format(round(glb.NEUTRAL_SRGB[0] * 255))


def test_figures_count_once_in_the_cache_and_state_their_size(tmp_path):
    """One drawing, one count: the figure set is one cache entry (its index and its files), so a
    first render counts one miss and a second one hit, as the build's log line reports them.
    Each figure carries its SVG's size in CSS pixels (96 px per 72 pt), read here from the SVG's
    root element, so that the page's <img> has it before the image loads."""
    import xml.etree.ElementTree as ET

    from paper_support import study_store
    from sitegen.render.cache import RenderCache
    from sitegen.render.figures import render_figures

    store = study_store(tmp_path / "results")
    tables = (store.read_per_crop(), store.read_table("region_matched"),
              store.read_table("effect_sizes"))
    cache = RenderCache(tmp_path / "cache")
    first = render_figures(*tables, tmp_path / "one", cache=cache)
    assert (cache.hits, cache.misses) == (0, 1)
    second = render_figures(*tables, tmp_path / "two", cache=cache)
    assert (cache.hits, cache.misses) == (1, 1)
    assert second == first and len(first) >= 3
    for fig in first:
        root = ET.parse(tmp_path / "one" / Path(fig.svg).name).getroot()
        width, height = (float(root.get(a).removesuffix("pt")) * 4 / 3 for a in ("width", "height"))
        assert (fig.width, fig.height) == (round(width), round(height)), fig.key
        assert fig.width > 200 and fig.height > 100


def test_strip_rows_share_their_axis_and_effect_rows_give_their_counts(tmp_path, monkeypatch):
    """The strip plot's tissues compare at a glance (each row one y-axis, shared by its
    columns), and each row of the effect-size matrix gives its crop counts (Chemical/HPF), read
    here from the study's effect-size table."""
    from paper_support import study_store
    from sitegen.render import figures

    drawn = {}
    save = figures._save

    def keep(fig, out_dir, key, prefix="figures"):
        drawn[key] = fig  # each figure as drawn, before it is saved and closed
        return save(fig, out_dir, key, prefix)

    monkeypatch.setattr(figures, "_save", keep)
    store = study_store(tmp_path / "results")
    effects = store.read_table("effect_sizes")
    figures.render_figures(store.read_per_crop(), store.read_table("region_matched"), effects,
                           tmp_path / "figs")
    strip = drawn["strip"]
    rows = strip.axes[0].get_gridspec().nrows
    cols = strip.axes[0].get_gridspec().ncols
    grid = [[strip.axes[r * cols + c] for c in range(cols)] for r in range(rows)]
    for r in range(rows):
        for c in range(1, cols):
            assert grid[r][0].get_shared_y_axes().joined(grid[r][0], grid[r][c])
    assert not grid[0][0].get_shared_y_axes().joined(grid[0][0], grid[1][0])
    labels = [t.get_text() for t in drawn["cliffs_delta"].axes[0].get_yticklabels()]
    expected = [f"{r.tissue}: {r.region_group} ({r.n_chem}/{r.n_hpf})"
                for r in effects.drop_duplicates(["tissue", "region_group"]).itertuples()]
    assert labels == expected


def test_a_columns_tooltip_words_its_unit():
    """A label has no unit in its tooltip, a dimensionless value says so, and a statistic of a
    table of several measures names the row's measure as its unit."""
    from sitegen.render.views import column_tip
    from sitegen.schema import PER_CROP_COLUMNS, ROW_UNIT, SUITE_TABLE_COLUMNS

    assert column_tip("tissue", PER_CROP_COLUMNS["tissue"]) == (
        f"tissue: {PER_CROP_COLUMNS['tissue'].meaning}")
    assert column_tip("frac_convex", PER_CROP_COLUMNS["frac_convex"]).endswith(" [dimensionless]")
    # A flag (stored True / False) says yes or no, not 'dimensionless'.
    flags = [name for name, doc in PER_CROP_COLUMNS.items() if doc.dtype == "bool"]
    assert flags
    for name in flags:
        assert column_tip(name, PER_CROP_COLUMNS[name]).endswith(" [yes/no]"), name
    assert column_tip("gap_p50_nm", PER_CROP_COLUMNS["gap_p50_nm"]).endswith(" [nm]")
    doc = SUITE_TABLE_COLUMNS["suite_stats_native"]["chem_median"]
    assert doc.unit == ROW_UNIT
    assert column_tip("chem_median", doc) == (
        "chem_median: Median over the Chemical crops. [the row's measure's unit]")
    assert column_tip("nothing", None) == "nothing"
    # Through what the pages use: a table's header, and the suite's per-crop definitions.
    from sitegen.render.site import column_doc_text
    from sitegen.render.views import column_header

    assert column_header("per_crop", "tissue")[1] == column_tip("tissue", PER_CROP_COLUMNS["tissue"])
    assert column_header("suite_stats_native", "chem_median")[1] == column_tip("chem_median", doc)
    assert column_doc_text("native_voronoi_gap", "crop") == (
        "crop: Crop name, unique in the table (CellMap's are 'crop<N>').")


def _page_context(root, per_crop, **extra):
    import pandas as pd

    from sitegen.config import parse_config
    from sitegen.render import page_globals, pages, site

    config = parse_config({}, root=root, where="(test)")
    data = site.SiteData(per_crop=pd.DataFrame(per_crop), tables={}, tables_from_store=True,
                         manifest={}, catalog=[], entries=(), suite={})
    return page_globals.Context(config=config, data=data, figures=[], assets={}, outlier_crops={},
                                env=site._environment(pages._search_dirs(config, "templates")),
                                built="x", base_url=site.DEFAULT_LOCAL_BASE, **extra)


def test_methods_counts_anisotropic_voxels_as_the_crop_pages_do(tmp_path):
    """A native voxel that is not three finite edges ('nan,nan,nan', '16,nan,16') is not
    'not equal along the three axes': Methods once counted it (NaN is unequal to itself), while
    the crop pages (_anisotropic) said no."""
    from sitegen.render import page_globals, site

    ctx = _page_context(tmp_path, {
        "crop": ["c1", "c2", "c3", "c4"], "tissue": "Liver", "prep": "Chemical",
        "region_group": "", "native_voxel_nm": ["nan,nan,nan", "16,nan,16", "8,8,8", "4,4,8"]})
    helpers = page_globals.PageGlobals(ctx, "methods.html", page_globals.Stash()).as_globals()
    got = helpers["native_voxels"]()
    assert got["n_anisotropic"] == 1          # 4,4,8 alone
    assert [site._anisotropic(t) for t in ctx.data.per_crop["native_voxel_nm"]] == [
        False, False, False, True]


def test_an_untitled_page_has_one_name_in_the_navigation_and_as_its_heading(tmp_path):
    """content/pages/lab-notes.md without a title: 'Lab Notes' in the navigation, the <title>
    and the <h1> (the heading once read 'Lab-Notes'); an empty title counts as none."""
    import re

    from sitegen.render import pages, site

    own = tmp_path / "content" / "pages"
    own.mkdir(parents=True)
    (own / "lab-notes.md").write_text("Words.\n", encoding="utf-8")
    (own / "field-log.md").write_text("---\ntitle:\n---\nMore words.\n", encoding="utf-8")
    from sitegen.config import parse_config

    ctx = _page_context(tmp_path, {"crop": ["c1"], "tissue": "Liver", "prep": "Chemical",
                                   "region_group": ""},
                        pages=pages.site_pages(parse_config({}, root=tmp_path, where="(test)")))
    labels = {stem: label for stem, _, label in ctx.pages}
    assert labels["lab-notes"] == "Lab Notes" and labels["field-log"] == "Field Log"
    for stem, name in (("lab-notes", "Lab Notes"), ("field-log", "Field Log")):
        html = site._render_markdown_page(ctx, stem, f"{stem}.html")
        assert re.search(r"<title>\s*" + name + r"\b", html), stem
        assert re.findall(r"<h1>([^<]*)</h1>", html) == [name], stem


@pytest.mark.parametrize("text, meta, body", [
    ("---\n---\nBody\n", {}, "Body\n"),                     # empty, as MkDocs reads it
    ("---\ntitle: T\n---\nBody\n", {"title": "T"}, "Body\n"),
    ("---\ntitle: T\n---", {"title": "T"}, ""),             # closed on the file's last line
    ("No front matter\n---\n", {}, "No front matter\n---\n"),
])
def test_front_matter_is_read_between_two_lines_of_three_dashes(text, meta, body):
    from sitegen.render.pages import _split_front_matter

    assert _split_front_matter(text) == (meta, body)


def test_front_matter_without_its_closing_line_is_refused_naming_the_file():
    from pathlib import Path

    from sitegen.errors import ConfigError
    from sitegen.render.pages import _split_front_matter

    with pytest.raises(ConfigError, match=r"^notes\.md:1: front matter opened by '---' is never "
                                          r"closed"):
        _split_front_matter("---\ntitle: T\nBody\n", Path("notes.md"))


def test_the_effect_size_table_names_the_measures_its_deltas_compare():
    """Cliff's delta is taken on each crop's median |H| and |d| (and g): the table's metric
    column says |H|, |d| and g, as the paper's table ($|H|$, $|d|$, $g$) and the heat map do,
    not the bare keys 'H' and 'd' the CSV keeps, which read as the signed curvature."""
    import pandas as pd

    from sitegen.render.views import table_view
    from sitegen.schema import TABLE_COLUMNS

    columns = list(TABLE_COLUMNS["effect_sizes"])
    rows = []
    for metric, column in (("H", "abs_curvature_p50_nm-1"), ("d", "abs_deviation_p50_nm"),
                           ("g", "gap_p50_nm")):
        row = {c: 0.5 for c in columns}
        row.update(tissue="Liver", region_group="apical", metric=metric, column=column,
                   n_chem=3, n_hpf=4, ci_method="exact bootstrap", p_method="exact")
        rows.append(row)
    view = table_view(pd.DataFrame(rows, columns=columns), "effect_sizes")
    shown = [next(cell["text"] for cell in row["cells"] if cell["column"] == "metric")
             for row in view["rows"]]
    assert shown == ["|H|", "|d|", "g"]


@pytest.mark.parametrize("analysis, clauses", [
    ({}, []),
    ({"surface_level": 0.4}, ["the suite's own level, where a smoothed flat membrane stays in "
                              "place, not section 3's 0.4"]),
    ({"ecs_facing_radius_vox": 2}, ["the test of section 7 at its default radius, not the 2 "
                                    "voxels set there"]),
])
def test_methods_names_the_suites_own_surface_where_metric8s_settings_differ(
        tmp_path, analysis, clauses):
    """The suite surfaces its cells at its own level and ECS radius (roughness.SURFACE_LEVEL,
    ECS_FACING_RADIUS_VOX), whatever [analysis] sets for Metric 8; Methods said "as in section
    3 ... at 0.5" and "within one voxel, the test of section 7" as typed text, which a changed
    [analysis] surface_level or ecs_facing_radius_vox made untrue of section 3 and 7."""
    import dataclasses
    import re

    from sitegen.analysis.params import Params
    from sitegen.render import site

    from sitegen.catalog import load_catalog
    from sitegen.store import Store

    # The study's own store and catalog, as the project keeps them.
    root = Path(__file__).resolve().parents[1]
    ctx = _page_context(tmp_path, {"crop": []})
    ctx = dataclasses.replace(ctx, data=site.gather(Store(root / "study" / "results"),
                                                    load_catalog(root / "content" / "crops_study.csv")))
    ctx = dataclasses.replace(ctx, config=dataclasses.replace(
        ctx.config, analysis=dataclasses.replace(Params(), **analysis)))
    html = site._render_markdown_page(ctx, "methods", "methods.html")
    text = " ".join(re.sub(r"<[^>]+>", "", html).split())
    suite = text.split("Roughness and protrusion density")[1]
    assert "marching cubes at 0.5" in suite and "within 1 voxel (max-norm, the test of section 7" \
        in suite
    for clause in ("the suite's own level", "at its default radius"):
        assert (clause in suite) == any(clause in c for c in clauses), clause
    for clause in clauses:
        assert clause in suite, clause


@pytest.mark.parametrize("confidence, enough, short", [
    (0.95, "six", "50 % with two crops, 75 % with three, 88 % with four, 94 % with five"),
    (0.90, "five", "50 % with two crops, 75 % with three, 88 % with four"),
    (0.70, "three", "50 % with two crops"),
])
def test_the_bootstrap_coverage_sentence_follows_the_confidence_level(tmp_path, monkeypatch,
                                                                      confidence, enough, short):
    """Methods and Results said "below about six crops" and listed the coverages as typed
    text; they follow sitegen.stats.CONFIDENCE. The coverage of [min, max] for the median of n
    continuous draws is 1 - P(all n on one side) = 1 - 2 (1/2)^n, counted here from the
    binomial law, independently of the helper's closed form."""
    from math import comb

    import sitegen.stats as stats_module
    from sitegen.render import page_globals

    monkeypatch.setattr(stats_module, "CONFIDENCE", confidence)
    ctx = _page_context(tmp_path, {"crop": ["c1"], "tissue": "Liver", "prep": "Chemical",
                                   "region_group": ""})
    helpers = page_globals.PageGlobals(ctx, "methods.html", page_globals.Stash()).as_globals()
    got = helpers["bootstrap_coverage"]()
    assert got == {"enough": enough, "short": short}
    cover = {n: 1 - sum(comb(n, k) for k in (0, n)) / 2**n for n in range(2, 12)}
    fewest = min(n for n, c in cover.items() if c >= confidence)
    assert enough == ["two", "three", "four", "five", "six", "seven"][fewest - 2]
    assert [f"{100 * cover[n]:.0f} %" for n in range(2, fewest)] == \
        [part.split(" with")[0].lstrip("and ") for part in short.split(", ")]


def test_methods_counts_the_measures_the_suite_statistics_test(tmp_path):
    """"some twenty measures" was typed; the page now says how many measures the suite's
    statistics test, which is how many distinct measures the study's own suite table holds."""
    import dataclasses
    import re

    from sitegen.catalog import load_catalog
    from sitegen.render import site
    from sitegen.store import Store

    root = Path(__file__).resolve().parents[1]
    store = Store(root / "study" / "results")
    ctx = _page_context(tmp_path, {"crop": []})
    ctx = dataclasses.replace(ctx, data=site.gather(store, load_catalog(
        root / "content" / "crops_study.csv")))
    html = site._render_markdown_page(ctx, "methods", "methods.html")
    said = re.search(r"The tables test up to (\d+)\s+measures", re.sub(r"<[^>]+>", "", html))
    published = store.read_published("suite_stats_native")
    assert said and int(said.group(1)) == published["column"].nunique() == 22, said


def test_the_suite_figure_and_the_crop_pages_follow_the_scales_the_store_holds():
    """At the study's scales and thresholds the suite figure's panels and a crop page's suite
    rows are the study's; at a build's own, the figure draws the roughness at the middle of its
    scales (the study's 60 of 30, 60, 120) and the contact share under its smallest threshold,
    or 40 nm where that is one of them, and a crop page shows the roughness at every scale."""
    import pandas as pd

    from sitegen.render.figures import SUITE_PANEL, suite_panels
    from sitegen.render.views import CROP_SUITE_COLUMNS, crop_suite_columns

    study = {c for c, _ in SUITE_PANEL}
    assert suite_panels(study) == list(SUITE_PANEL)
    own = (study - {"roughness_rms_nm_p60", "contact_fractions_p40"}) | {
        "roughness_rms_nm_p40", "roughness_rms_nm_p80", "roughness_rms_nm_p160",
        "contact_fractions_p25", "contact_fractions_p50"}
    panels = dict(suite_panels(own))
    assert panels["roughness_rms_nm_p80"] == "roughness at 80 nm (nm)"
    assert panels["contact_fractions_p25"] == "share of Voronoi faces under 25 nm"
    assert len(panels) == len(SUITE_PANEL)
    assert "roughness_rms_nm_p60" not in dict(suite_panels(study - {"roughness_rms_nm_p60"}))

    def tables(scales, thresholds):
        return {"native_topology": pd.DataFrame(columns=[f"roughness_rms_nm_p{s:g}" for s in scales]),
                "matched_voronoi_gap": pd.DataFrame(
                    columns=[f"contact_fractions_p{t:g}" for t in thresholds])}

    assert crop_suite_columns(tables((30, 60, 120), (20, 40, 80, 160, 320))) == list(CROP_SUITE_COLUMNS)
    assert crop_suite_columns({}) == list(CROP_SUITE_COLUMNS)
    columns = [c for _, c, _ in crop_suite_columns(tables((40.5, 80), (25, 50)))]
    assert [c for c in columns if c.startswith("roughness")] == ["roughness_rms_nm_p40.5",
                                                                 "roughness_rms_nm_p80"]
    assert [c for c in columns if c.startswith("contact")] == ["contact_fractions_p25"]
    assert len(columns) == len(CROP_SUITE_COLUMNS) - 1


def test_and_list_joins_text_and_markup_as_a_sentence_does():
    """One helper lists things in prose everywhere: 'a', 'a and b', 'a, b and c'; a list of
    markup stays markup, and a plain string in it is escaped rather than injected."""
    from markupsafe import Markup

    from sitegen.render.quantities import and_list

    assert [and_list(x) for x in ([], ["a"], ["a", "b"], ["a", "b", "c"])] == [
        "", "a", "a and b", "a, b and c"]
    assert and_list(["8", "16", "32"], "or") == "8, 16 or 32"
    listed = and_list([Markup("<code>x</code>"), "<y>", Markup("<code>z</code>")])
    assert isinstance(listed, Markup)
    assert listed == "<code>x</code>, &lt;y&gt; and <code>z</code>"
    # Markup anywhere in the list makes it markup, whatever comes first.
    assert and_list(["<a>", Markup("<b>x</b>"), Markup("<i>y</i>")]) == (
        "&lt;a&gt;, <b>x</b> and <i>y</i>")


def test_a_missing_page_names_every_folder_tried_even_one_that_does_not_exist(tmp_path,
                                                                           monkeypatch):
    """A sitegen installed away from its checkout has no content/pages/ of its own: the error
    lists that folder too, marked as missing, rather than an empty list."""
    from sitegen.config import load_config
    from sitegen.errors import ConfigError
    from sitegen.render import pages

    (tmp_path / "sitegen.toml").write_text("")
    config = load_config(tmp_path / "sitegen.toml")
    monkeypatch.setattr(pages, "REPO_ROOT", tmp_path / "site-packages")
    with pytest.raises(ConfigError) as err:
        pages._find_page(config, "index")
    assert str(err.value).startswith(
        f"content page index.md not found (looked in {tmp_path / 'content' / 'pages'} (no such "
        f"folder) and {tmp_path / 'site-packages' / 'content' / 'pages'} (no such folder)); ")


def test_the_flat_cut_bracket_holds_the_cut_the_shares_were_counted_at():
    """Independent of the bracket's rules: crops whose |H| are drawn from log-normal spreads of
    different scales, each with its quartiles and its flat share counted at a known cut c. The
    bracket read back holds c, and tightens as crops whose quartiles fall near c are added; rows
    without numbers, or with a share but no quartiles, bound nothing."""
    import pandas as pd

    from sitegen.render.views import flat_cut_bracket

    cut = 0.002
    rng = np.random.default_rng(3)
    rows = []
    for i, scale in enumerate(np.geomspace(0.0005, 0.01, 40)):
        h = np.abs(rng.lognormal(np.log(scale), 0.8, 5000))
        p25, p50, p75 = np.percentile(h, [25, 50, 75])
        rows.append({"crop": f"crop{i}", "fraction_flat": float(np.mean(h <= cut)),
                     "curvature_abs_p25_per_nm": p25, "curvature_abs_median_per_nm": p50,
                     "curvature_abs_p75_per_nm": p75})
    table = pd.DataFrame(rows)
    few = flat_cut_bracket([table.iloc[::8]])
    many = flat_cut_bracket([table])
    assert few["lo"] <= cut <= few["hi"] and many["lo"] <= cut <= many["hi"]
    assert many["hi"] - many["lo"] < few["hi"] - few["lo"]
    assert many["n"] == 40 and few["n"] == 5
    # Split over the native and matched tables, the bracket is their intersection.
    assert flat_cut_bracket([table.iloc[:20], table.iloc[20:]]) == many
    blank = table.assign(fraction_flat=np.nan)
    assert flat_cut_bracket([blank]) is None
    assert flat_cut_bracket([table[["crop", "fraction_flat"]], None]) is None
    # Rows that contradict each other (a share above 1/2 with a median above another row's
    # median whose share is below 1/2) allow no cut at all.
    contradiction = pd.DataFrame([
        {"crop": "a", "fraction_flat": 0.6, "curvature_abs_median_per_nm": 0.003},
        {"crop": "b", "fraction_flat": 0.4, "curvature_abs_median_per_nm": 0.001}])
    assert flat_cut_bracket([contradiction]) is None


def _row(crop, h, cut):
    """A suite topology row of |H| values h counted at a flat cut ``cut``."""
    h = np.asarray(h, float)
    p25, p50, p75 = np.percentile(h, [25, 50, 75])
    return {"crop": crop, "fraction_flat": float(np.mean(h <= cut)),
            "curvature_abs_p25_per_nm": p25, "curvature_abs_median_per_nm": p50,
            "curvature_abs_p75_per_nm": p75}


def test_a_share_equal_to_a_quartiles_level_bounds_nothing_by_that_quartile():
    """A flat share of exactly 1/2 (2 of 4 vertices at or below c) says c lies between the 2nd
    and 3rd smallest |H|: the interpolated median may lie on either side of c. Row a's median
    (2.5e-3) is above c = 2.2e-3, row b's (2.15e-3) below it; neither may bound the cut.
    By hand: a gives lo >= p25 = 1.75e-3, hi <= p75 = 3.25e-3; b gives lo >= 1.75e-3,
    hi <= p75 = 2.475e-3."""
    from sitegen.render.views import flat_cut_bracket

    cut = 2.2e-3
    table = pd.DataFrame([_row("a", [1e-3, 2e-3, 3e-3, 4e-3], cut),
                          _row("b", [1.0e-3, 2.0e-3, 2.3e-3, 3.0e-3], cut)])
    assert list(table["fraction_flat"]) == [0.5, 0.5]
    found = flat_cut_bracket([table])
    assert found is not None
    assert found["lo"] == pytest.approx(1.75e-3) and found["hi"] == pytest.approx(2.475e-3)
    assert found["lo"] <= cut <= found["hi"] and found["n"] == 2


def test_rows_that_bound_the_cut_on_one_side_only_give_none():
    """Every share below 1/4: each row puts c below its p25, none above anything."""
    from sitegen.render.views import flat_cut_bracket

    cut = 1e-4
    table = pd.DataFrame([_row("a", [1e-3, 2e-3, 3e-3, 4e-3], cut),
                          _row("b", [2e-3, 3e-3, 4e-3, 5e-3], cut)])
    assert flat_cut_bracket([table]) is None


def test_the_crops_counted_are_those_with_a_share_and_a_quartile():
    """``n`` is printed as "all n crops" on Methods: a row with no quartiles (or no share)
    bounds nothing and is not counted."""
    from sitegen.render.views import flat_cut_bracket

    cut = 2.2e-3
    rows = [_row("a", [1e-3, 2e-3, 3e-3, 4e-3], cut), _row("b", [1e-3, 2e-3, 2.3e-3, 3e-3], cut)]
    blank = {**_row("c", [1e-3, 2e-3, 3e-3, 4e-3], cut), "curvature_abs_p25_per_nm": np.nan,
             "curvature_abs_median_per_nm": np.nan, "curvature_abs_p75_per_nm": np.nan}
    no_share = {**_row("d", [1e-3, 2e-3, 3e-3, 4e-3], cut), "fraction_flat": np.nan}
    found = flat_cut_bracket([pd.DataFrame(rows + [blank, no_share])])
    assert found["n"] == 2


def test_a_topology_table_without_flat_shares_is_skipped_not_a_crash():
    """A topology table without flat shares bounds nothing: it is skipped, not a KeyError."""
    from sitegen.render.views import flat_cut_bracket

    table = pd.DataFrame([_row("a", [1e-3, 2e-3, 3e-3, 4e-3], 2.2e-3)])
    assert flat_cut_bracket([table.drop(columns="fraction_flat")]) is None


def test_rows_that_put_the_cut_at_and_strictly_below_one_value_contradict_each_other():
    """A share above 1/2 puts c at or above that row's median, a share below 1/2 strictly below
    its median: two rows with the same median, one above and one below, allow no cut."""
    from sitegen.render.views import flat_cut_bracket

    rows = [{"crop": "a", "fraction_flat": 0.6, "curvature_abs_median_per_nm": 2e-3},
            {"crop": "b", "fraction_flat": 0.4, "curvature_abs_median_per_nm": 2e-3}]
    assert flat_cut_bracket([pd.DataFrame(rows)]) is None


def test_a_poster_shades_lightly_so_its_colours_stay_the_bars():
    """A white sphere (H near 0 everywhere) drawn as a poster: its faces seen edge-on are its
    darkest, and stay at or above SHADE_FLOOR (80 %) of white, far from the grey that says "no
    value" (glb.NEUTRAL_SRGB, 55 %), which white faces reached when the shading went down to
    55 %. Edge pixels blend with the background, so the darkest 0.5 % are left out."""
    import io as _io

    import trimesh
    from matplotlib import image as mpimg

    from sitegen.render.glb import NEUTRAL_SRGB
    from sitegen.render.posters import BACKGROUND, SHADE_FLOOR, poster_png

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=500.0)
    white = np.ones((len(sphere.vertices), 3))
    png = mpimg.imread(_io.BytesIO(poster_png(sphere.vertices, sphere.faces, white)))[..., :3]
    ground = np.array([int(BACKGROUND[i:i + 2], 16) / 255 for i in (1, 3, 5)])
    mesh = png[np.abs(png - ground).max(axis=2) > 0.02]
    assert len(mesh) > 0.2 * png.shape[0] * png.shape[1]
    darkest = np.quantile(mesh.min(axis=1), 0.005)
    print(f"\nposter of a white sphere: darkest 0.5 % quantile {darkest:.3f}")
    assert darkest >= SHADE_FLOOR - 0.02
    assert darkest - NEUTRAL_SRGB[0] > 0.2


def test_the_outlier_tables_flagged_on_column_reads_as_the_cards_and_the_paper_say_it():
    """The store's channel is H, d or both; the site's table prints '|H|', '|d|' and '|H| and
    |d|', as the candidates' cards do and the paper's table does ($|H|$ and $|d|$); it
    printed 'both'."""
    frame = pd.DataFrame({
        "crop": ["a", "b", "c"], "tissue": ["Liver"] * 3, "region_group": ["Lobule"] * 3,
        "prep": ["Chemical"] * 3, "channel": ["both", "H", "d"],
        "abs_curvature_p50_nm-1": [0.006] * 3, "H_ratio": [2.6] * 3, "group_median_H": [0.002] * 3,
        "abs_deviation_p50_nm": [3.6] * 3, "d_ratio": [2.7] * 3, "group_median_d": [1.3] * 3,
        "group_n": [6] * 3})
    from sitegen.render import paper
    from sitegen.render.views import table_view

    view = table_view(frame, "outliers")
    shown = {row["key"].split("|")[0] if "|" in row["key"] else row["key"]:
             [c["text"] for c in row["cells"] if c["column"] == "channel"][0]
             for row in view["rows"]}
    # Each crop its own label (a check of the set of labels alone passed with two swapped).
    assert shown == {"a": "|H| and |d|", "b": "|H|", "c": "|d|"}
    in_paper = {row["crop"]: paper._flagged_on(row).text for _, row in frame.iterrows()}
    assert in_paper == {"a": "$|H|$ and $|d|$", "b": "$|H|$", "c": "$|d|$"}
