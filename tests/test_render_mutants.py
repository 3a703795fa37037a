"""Behaviour of the gallery's link, mesh and GLB makers that the other site tests leave open.

Found by a mutation review of ``sitegen.render.neuroglancer``, ``urls``, ``glb`` and
``gallery``. Every expected value here comes from a specification (the glTF 2.0 binary format,
KHR_materials_unlit, Neuroglancer's URL state and legacy mesh formats, CellMap's label
encoding), from a module's docstring, or from an independent computation (the GLB and the mesh
fragments are parsed with ``struct``; the link's JSON state is decoded with ``urllib`` and
``json``; the decimation is recomputed from its documented algorithm).
"""

from __future__ import annotations

import json
import math
import struct
import urllib.parse
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sitegen.errors import StoreError
from sitegen.render import glb
from sitegen.render import neuroglancer as ng
from sitegen.render.urls import relative_url, site_path

BUCKET_CROP = ("s3://janelia-cosem-datasets/jrc_mus-liver-3/jrc_mus-liver-3.zarr/recon-1/labels/"
               "groundtruth/crop1044")


# --- helpers -------------------------------------------------------------------------------------

def _state(url: str) -> dict:
    """The JSON state of a Neuroglancer URL, decoded as the app does: everything after '#!',
    percent-decoded once, is the JSON."""
    assert url.startswith(ng.NEUROGLANCER_APP + "#!"), url[:60]
    return json.loads(urllib.parse.unquote(url.split("#!", 1)[1]))


def _layer(state: dict, name: str) -> dict:
    (layer,) = [layer for layer in state["layers"] if layer["name"] == name]
    return layer


def _urls(layer: dict) -> list[str]:
    source = layer["source"]
    items = source if isinstance(source, list) else [source]
    return [s if isinstance(s, str) else s["url"] for s in items]


def _sphere(subdivisions=3, radius=400.0):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def _parse_glb(data: bytes):
    """(json dict, bin chunk) of a GLB, by the glTF 2.0 binary container layout: a 12-byte
    header (magic 'glTF', version 2, total length), then chunks of (uint32 length, uint32 type,
    data): JSON (0x4E4F534A) first, then BIN (0x004E4942), each a multiple of 4 bytes long."""
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    offset, chunks = 12, []
    while offset < len(data):
        clen, ctype = struct.unpack_from("<II", data, offset)
        assert clen % 4 == 0
        chunks.append((ctype, data[offset + 8: offset + 8 + clen]))
        offset += 8 + clen
    assert offset == len(data)
    assert chunks[0][0] == 0x4E4F534A and chunks[1][0] == 0x004E4942
    tree = json.loads(chunks[0][1].decode("utf-8"))  # JSON padding is spaces: json ignores it
    return tree, chunks[1][1]


_COMPONENT = {5120: ("b", 1), 5121: ("B", 1), 5122: ("h", 2), 5123: ("H", 2), 5125: ("I", 4),
              5126: ("f", 4)}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def _accessor(tree: dict, blob: bytes, index: int) -> np.ndarray:
    acc = tree["accessors"][index]
    view = tree["bufferViews"][acc["bufferView"]]
    fmt, size = _COMPONENT[acc["componentType"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    # glTF 2.0 (3.6.2.4): an accessor's offset is a multiple of its component size.
    assert start % size == 0
    width = _WIDTH[acc["type"]]
    stride = view.get("byteStride") or size * width
    rows = [struct.unpack_from("<" + fmt * width, blob, start + i * stride)
            for i in range(acc["count"])]
    return np.array(rows)


def _glb_mesh(data: bytes):
    tree, blob = _parse_glb(data)
    (prim,) = tree["meshes"][0]["primitives"]
    pos = _accessor(tree, blob, prim["attributes"]["POSITION"])
    col = _accessor(tree, blob, prim["attributes"]["COLOR_0"])
    idx = _accessor(tree, blob, prim["indices"]).reshape(-1, 3)
    return tree, prim, pos, col, idx


# --- Neuroglancer: the URL and its state ---------------------------------------------------------

def test_link_is_the_apps_json_state_with_the_analysed_cell_in_saturated_yellow():
    """The link is the app's address, '#!' and the percent-encoded JSON state (Neuroglancer's
    URL state format), with no raw '#' in the fragment (HTML forbids it there); once decoded,
    the analysed cell's colour is a '#rrggbb' string that is a saturated yellow, as the module
    documents (high red and green, little blue)."""
    geometry = ng.crop_geometry({"voxel_size_nm": [8, 8, 8], "offset_nm": [0, 0, 0],
                                 "shape": [4, 4, 4], "cell_ids": [1, 2]})
    url = ng.crop_link(dataset="jrc_mus-liver-3", source=BUCKET_CROP, geometry=geometry,
                       analysed_cell=2)
    assert url.startswith("https://neuroglancer-demo.appspot.com/#!")
    assert "#" not in url.split("#!", 1)[1]
    colours = _layer(_state(url), "cells")["segmentColors"]
    assert list(colours) == ["2"]
    hex_colour = colours["2"]
    assert len(hex_colour) == 7 and hex_colour[0] == "#"
    r, g, b = (int(hex_colour[i:i + 2], 16) / 255 for i in (1, 3, 5))
    assert r > 0.9 and g > 0.6 and b < 0.2, hex_colour


def test_the_analysed_cell_is_coloured_only_when_the_link_shows_it():
    """crop_link: the analysed cell is 'coloured ANALYSED_COLOUR when the link shows it'; a
    cell the link selects no segment for gets no colour entry."""
    geometry = ng.crop_geometry({"cell_ids": [1, 2]})
    state = _state(ng.crop_link(dataset="ds", source=BUCKET_CROP, geometry=geometry,
                                analysed_cell=9))
    cells = _layer(state, "cells")
    assert sorted(cells["segments"], key=int) == ["1", "2"]
    assert not cells.get("segmentColors")
    # ... and the other cells keep Neuroglancer's colours, there being no analysed one to pick out.
    assert "segmentDefaultColor" not in cells


def test_the_other_cells_are_grey_so_only_the_analysed_one_is_yellow():
    """Neuroglancer's own colours of some ids are yellows close to the analysed cell's (the
    package's hex_string_from_segment_id gives id 6 #ffda45 and id 13 #ffe031, in a crop of 20
    cells three were yellow): with an analysed cell shown, every other cell is drawn in one
    grey, far from its yellow."""
    from neuroglancer.segment_colors import hex_string_from_segment_id

    assert hex_string_from_segment_id(0, 6) == "#ffda45"   # the collision, as the package has it
    geometry = ng.crop_geometry({"cell_ids": list(range(1, 21))})
    cells = _layer(_state(ng.crop_link(dataset="ds", source=BUCKET_CROP, geometry=geometry,
                                       analysed_cell=5)), "cells")
    assert cells["segmentColors"] == {"5": ng.ANALYSED_COLOUR}
    grey = cells["segmentDefaultColor"]
    r, g, b = (int(grey[i:i + 2], 16) for i in (1, 3, 5))
    assert max(r, g, b) - min(r, g, b) < 16, grey       # a grey: no hue of its own
    yr, yg, yb = (int(ng.ANALYSED_COLOUR[i:i + 2], 16) for i in (1, 3, 5))
    assert abs(yb - b) > 100, grey                      # and nothing like the yellow


@pytest.mark.parametrize("recorded,source", [
    (None, "recon-1/em/fibsem-uint8"),                 # not looked up: the 8-bit one
    ("recon-1/em/fibsem-uint16", "recon-1/em/fibsem-uint16"),
    ("", None),                                        # looked up, none there: no EM layer
])
def test_the_em_layer_names_the_volume_the_build_found(recorded, source):
    """The build looks up which EM volume a bucket crop's dataset holds (SPEC: -uint8, -uint16
    or -int16) and records it in the crop's manifest entry; the link's EM layer names that one,
    and none at all where the dataset holds none of them."""
    entry = {"crop": {"cell_ids": [1], **({"em_array": recorded} if recorded is not None else {})}}
    state = _state(ng.crop_link(dataset="jrc_mus-liver-3", source=BUCKET_CROP,
                                geometry=ng.crop_geometry(entry)))
    layers = {layer["name"]: layer for layer in state["layers"]}
    # Only the volume named without a record is "assumed" (Methods counts those links).
    assert ng.em_assumed(BUCKET_CROP, ng.crop_geometry(entry)) is (recorded is None)
    assert not ng.em_assumed("phantom:sphere", ng.crop_geometry(entry))
    if source is None:
        assert "em" not in layers and "cells" in layers
    else:
        assert _urls(_layer(state, "em")) == [
            f"zarr://s3://janelia-cosem-datasets/jrc_mus-liver-3/jrc_mus-liver-3.zarr/{source}"]
    with pytest.raises(ValueError, match="^em_array: "):
        ng.crop_geometry({"crop": {"em_array": 16}})


@pytest.mark.parametrize("source,layout", [(BUCKET_CROP, "4panel"), ("phantom:sphere", "3d"),
                                           ("https://example.org/crop1.zarr", "4panel")])
def test_the_view_is_zoomed_to_the_crop_and_slices_only_a_volume(source, layout):
    """A crop of 256 x 128 x 128 voxels of 8 nm (2048 nm at its longest): the cross-sections
    show about 400 pixels of it per panel (2048 / 400 = 5.12 nm per pixel), the 3D view twice
    that extent (4096 nm); Neuroglancer's defaults, 1 nm per pixel and 1024 nm, showed a
    fraction of it. A link with a volume has four panels; one with the site's meshes alone (a
    phantom) one 3D view, not three empty slice panels beside it. Without the crop's shape the
    zoom is left to Neuroglancer."""
    geometry = ng.crop_geometry({"voxel_size_nm": [8, 8, 8], "offset_nm": [0, 0, 0],
                                 "shape": [256, 128, 128], "cell_ids": [1]})
    state = _state(ng.crop_link(dataset="ds", source=source, geometry=geometry,
                                mesh_url="http://127.0.0.1:8000/neuroglancer/crop1",
                                mesh_ids=(1,)))
    assert state["crossSectionScale"] == pytest.approx(5.12)
    assert state["projectionScale"] == pytest.approx(4096.0)
    assert state["layout"] == layout
    unknown = _state(ng.crop_link(dataset="ds", source=source,
                                  geometry=ng.crop_geometry({"cell_ids": [1]})))
    assert "crossSectionScale" not in unknown and "projectionScale" not in unknown


def test_each_ecs_layer_selects_the_masks_present_label():
    """An ECS class array is a CellMap semantic mask (encoding absent 0, present 1): each ECS
    layer selects segment 1, so Neuroglancer draws the mask rather than nothing."""
    geometry = ng.crop_geometry({"crop": {"ecs_classes_found": ["ecs", "bm"]}})
    state = _state(ng.crop_link(dataset="ds", source=BUCKET_CROP, geometry=geometry))
    for name in ("ecs", "bm"):
        assert _layer(state, name)["segments"] == ["1"], name
        assert _urls(_layer(state, name)) == [f"zarr://{BUCKET_CROP}/{name}"]


def test_the_mesh_source_names_the_folder_without_a_trailing_slash():
    """The site's meshes are 'precomputed://<site>/neuroglancer/<crop>' however the folder's
    URL was written (a base URL such as https://<user>.github.io/<repo>/ ends in a slash)."""
    url = ng.crop_link(dataset="p", source="phantom:sphere", geometry=ng.crop_geometry(None),
                       mesh_url="http://127.0.0.1:8000/site/neuroglancer/crop1/", mesh_ids=(3,))
    assert _urls(_layer(_state(url), "cells")) == [
        "precomputed://http://127.0.0.1:8000/site/neuroglancer/crop1"]


def test_a_bucket_crop_given_over_https_is_linked_as_the_bucket():
    """bucket_crop: the bucket's https form (and a trailing slash) is the same crop as its s3
    form, so the link has the em layer and s3 label sources, as for the s3 URL."""
    https = ("https://janelia-cosem-datasets.s3.amazonaws.com/jrc_mus-liver-3/jrc_mus-liver-3.zarr/"
             "recon-1/labels/groundtruth/crop1044/")
    assert ng.bucket_crop(https) == BUCKET_CROP
    assert ng.bucket_crop(BUCKET_CROP + "/") == BUCKET_CROP
    state = _state(ng.crop_link(dataset="jrc_mus-liver-3", source=https,
                                geometry=ng.crop_geometry(None)))
    assert [layer["name"] for layer in state["layers"]] == ["em", "ecs", "cells"]
    assert _urls(_layer(state, "ecs")) == [f"zarr://{BUCKET_CROP}/ecs"]
    assert _urls(_layer(state, "cells")) == [f"zarr://{BUCKET_CROP}/cell"]


# --- Neuroglancer: where the geometry comes from ------------------------------------------------

def test_the_builds_record_of_found_classes_wins_over_the_configured_ones():
    """Module docstring: the ECS layers are those the build found in the crop (its crop
    record's ecs_classes_found), before the configured ones (its source identity's
    ecs_classes), as a build's manifest entry holds both."""
    entry = {"source": {"source": BUCKET_CROP, "ecs_classes": ["ecs", "bm"]},
             "crop": {"ecs_classes_found": ["ecs"]}}
    assert ng.crop_geometry(entry).ecs_classes == ("ecs",)
    state = _state(ng.crop_link(dataset="ds", source=BUCKET_CROP, geometry=ng.crop_geometry(entry),
                                ecs_classes=("ecs", "bm")))
    assert [layer["name"] for layer in state["layers"]] == ["em", "ecs", "cells"]


def test_the_crop_record_wins_over_the_source_mapping():
    """crop_geometry: the build records the crop's metadata under 'crop'; a 'source' mapping
    of the same keys gives way to it."""
    entry = {"source": {"voxel_size_nm": [4, 4, 4], "offset_nm": [0, 0, 0], "shape": [2, 2, 2]},
             "crop": {"voxel_size_nm": [8, 8, 8], "offset_nm": [100, 200, 300],
                      "shape": [10, 20, 30]}}
    assert ng.crop_geometry(entry).centre_nm == pytest.approx((140.0, 280.0, 420.0))


def test_background_label_zero_is_not_a_cell():
    """cell_ids are instance ids; 0 is the background of an instance label array, so it is
    dropped, and the link selects only the cells."""
    geometry = ng.crop_geometry({"cell_ids": [5, 0, 3]})
    assert sorted(geometry.cell_ids) == [3, 5]
    state = _state(ng.crop_link(dataset="ds", source=BUCKET_CROP, geometry=geometry))
    assert sorted(_layer(state, "cells")["segments"], key=int) == ["3", "5"]


@pytest.mark.parametrize("field, value", [("shape", [1, 2, 3, 4]), ("voxel_size_nm", []),
                                          ("offset_nm", [0, 0, 0, 0])])
def test_a_triple_of_any_other_length_is_refused(field, value):
    """crop_geometry raises ValueError naming a field that is not three values (z, y, x): four
    values, or none, are as wrong as two."""
    with pytest.raises(ValueError, match=rf"^{field}: expected 3 values \(z, y, x\)"):
        ng.crop_geometry({field: value})


# --- Neuroglancer: the precomputed mesh files ----------------------------------------------------

def test_precomputed_files_are_listed_and_laid_out_as_the_legacy_format(tmp_path):
    """write_precomputed_meshes returns every file it wrote (info, each manifest and fragment);
    each fragment is uint32 vertex count, float32 x, y, z, uint32 indices, little-endian
    (parsed here with struct), in nm, with the winding reversed with the axes."""
    v = np.array([[10.0, 20.0, 30.0], [11.0, 21.0, 31.0], [12.0, 25.0, 35.0], [0.0, 1.0, 2.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    written = ng.write_precomputed_meshes(tmp_path / "m", {7: (v, f), 2: (v[:3], f[:1])})
    on_disk = {p for p in (tmp_path / "m").iterdir()}
    assert set(written) == on_disk and len(written) == len(on_disk) == 5
    data = (tmp_path / "m" / "7.frag").read_bytes()
    (n,) = struct.unpack_from("<I", data, 0)
    assert n == 4 and len(data) == 4 + 12 * 4 + 12 * 2
    xyz = np.array(struct.unpack_from("<12f", data, 4)).reshape(4, 3)
    tri = np.array(struct.unpack_from("<6I", data, 4 + 48)).reshape(2, 3)
    np.testing.assert_allclose(xyz, v[:, ::-1])
    np.testing.assert_array_equal(tri, [[2, 1, 0], [3, 2, 0]])


# --- imported geometry --------------------------------------------------------------------------

def test_imported_geometry_centres_on_the_records_translation_and_names_its_cell():
    """imported_geometry: a study record's translation_nm is OME-NGFF (centre of voxel 0), its
    'cell' is the analysed cell, and the crops with basement membrane voxels count bm as ECS."""
    records = [{"crop": "c1", "voxel_nm": 16, "translation_nm": [8, 8, 8],
                "crop_shape_vox": [10, 10, 10], "cell_ids": [4, 2, 9], "cell": 9},
               {"crop": "c2", "voxel_nm": 8, "translation_nm": [4, 4, 4],
                "crop_shape_vox": [2, 2, 2], "cell_ids": [1], "cell": 1}]
    classes = ng.study_ecs_classes([{"crop": "c1", "ecs_bm_voxels": "12"},
                                    {"crop": "c2", "ecs_bm_voxels": "0"}])
    assert classes == {"c1": ["ecs", "bm"], "c2": ["ecs"]}
    entry = ng.imported_geometry(records, provenance="test", ecs_classes=classes)
    c1 = entry["crops"]["c1"]
    assert c1["analysed_cell"] == 9 and c1["cell_ids"] == [2, 4, 9]
    geometry = ng.crop_geometry(c1)
    # corner = 8 - 16/2 = 0; centre = 0 + 10 * 16 / 2 = 80 on each axis.
    assert geometry.centre_nm == pytest.approx((80.0, 80.0, 80.0))
    assert geometry.ecs_classes == ("ecs", "bm")
    assert ng.crop_geometry(entry["crops"]["c2"]).ecs_classes == ("ecs",)


# --- site paths ---------------------------------------------------------------------------------

@pytest.mark.parametrize("parts", [("..",), ("crops", "../../outside.html"),
                                   ("crops/../../outside.html",)])
def test_no_site_path_leaves_the_site_root(parts):
    """site_path refuses anything that leaves the site: the parent itself, and a path whose
    '..' climbs above the root after another folder."""
    with pytest.raises(ValueError, match="inside the site root"):
        site_path(*parts)


def test_site_paths_are_normalised_and_a_dotted_name_is_no_parent():
    """site_path returns a normalised path; a file whose name merely starts with '..' stays
    inside the site."""
    assert site_path("crops", "../index.html") == "index.html"
    assert site_path("a/./b//c.html") == "a/b/c.html"
    assert site_path("..notes.html") == "..notes.html"


@pytest.mark.parametrize("from_page, expected", [("index.html", "./"), ("crops/crop1.html", "../")])
def test_the_root_given_as_a_dot_is_linked_as_a_folder(from_page, expected):
    """'.' is the site root (what site_path() returns): relative_url links it as the folder
    './' from a top-level page and '../' from a crop page, as for './'."""
    assert relative_url(from_page, ".") == expected


# --- GLB ----------------------------------------------------------------------------------------

def _box_mesh():
    """A closed box off the origin, z 1000..3000, y 2000..2400, x 5000..5100 nm."""
    import trimesh
    m = trimesh.creation.box(extents=[2000.0, 400.0, 100.0])
    v = np.asarray(m.vertices) + [2000.0, 2200.0, 5050.0]
    return v, np.asarray(m.faces)


def test_glb_positions_are_xyz_micrometres_centred_on_the_bounding_box():
    """Module docstring: vertices are written x, y, z in micrometres, centred on the bounding
    box (parsed from the binary chunk); the POSITION accessor carries min and max (required by
    glTF 2.0) equal to the data's."""
    v, f = _box_mesh()
    # Move one vertex inward so that the vertex mean is not the box centre.
    v = np.vstack([v, [[1500.0, 2100.0, 5010.0]]])
    srgb = np.full((len(v), 3), 0.5)
    tree, prim, pos, col, idx = _glb_mesh(glb.glb_bytes(v, f, srgb))
    expected = v[:, ::-1] / 1000.0
    expected = expected - (expected.min(axis=0) + expected.max(axis=0)) / 2
    np.testing.assert_allclose(pos, expected, atol=1e-6)
    np.testing.assert_allclose(pos.max(axis=0), [0.05, 0.2, 1.0], atol=1e-6)
    acc = tree["accessors"][prim["attributes"]["POSITION"]]
    np.testing.assert_allclose(acc["min"], pos.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(acc["max"], pos.max(axis=0), atol=1e-6)


def test_glb_vertices_are_opaque_and_carry_only_position_and_colour():
    """COLOR_0 is RGBA8 with alpha 255 on every vertex (an opaque surface); the primitive holds
    POSITION and COLOR_0 only, the contents FACE_BUDGET's byte estimate is made of (positions,
    RGBA8 colours and uint32 indices): no normals."""
    v, f = _box_mesh()
    tree, prim, pos, col, idx = _glb_mesh(glb.glb_bytes(v, f, np.full((len(v), 3), 0.25)))
    assert set(prim["attributes"]) == {"POSITION", "COLOR_0"}
    assert (col[:, 3] == 255).all()
    # 0.25 sRGB -> ((0.25 + 0.055) / 1.055) ** 2.4 = 0.0508 linear -> 13 of 255.
    assert (col[:, :3] == round(((0.25 + 0.055) / 1.055) ** 2.4 * 255)).all()
    # Indices keep the faces, with the z<->x reflection's reversed winding.
    np.testing.assert_array_equal(idx, f[:, ::-1])


def test_the_unlit_material_falls_back_to_a_rough_dielectric():
    """KHR_materials_unlit's implementation note: for clients without the extension, the
    fallback material has metallicFactor 0 and roughnessFactor above 0.5."""
    v, f = _box_mesh()
    tree, prim, *_ = _glb_mesh(glb.glb_bytes(v, f, np.full((len(v), 3), 0.5)))
    pbr = tree["materials"][prim["material"]]["pbrMetallicRoughness"]
    assert pbr.get("metallicFactor", 1.0) == 0.0       # glTF default is 1 (metal)
    assert pbr.get("roughnessFactor", 1.0) > 0.5


@pytest.mark.parametrize("lo, hi", [(math.nan, 1.0), (0.0, math.inf), (-math.inf, 0.0)])
def test_a_colour_range_must_be_finite(lo, hi):
    """channel_colors: the range 'should be finite with lo < hi'; a NaN or infinite end is
    refused, not turned into a scale."""
    with pytest.raises(ValueError, match="Invalid colour range"):
        glb.channel_colors(np.zeros(3), glb.CHANNELS["gap"], lo, hi)


# --- patch_mesh ---------------------------------------------------------------------------------

def _strip():
    """Four triangles in a row (vertices 0..5), each with its own per-vertex value."""
    v = np.array([[0, 0, 0], [0, 1, 0], [0, 0, 1], [0, 1, 1], [0, 0, 2], [0, 1, 2]], float)
    f = np.array([[0, 1, 2], [1, 3, 2], [2, 3, 4], [3, 5, 4]])
    vals = np.arange(6, dtype=float) + 1.0
    return {"vertices": v, "faces": f, "curvature": vals.copy(), "protrusion": vals * 10,
            "gap": vals * 100}


def test_patch_mesh_keeps_the_patch_faces_in_their_orientation():
    """patch_mesh returns the patch's faces only, each the same three vertices in the same
    order (the winding the GLB's reversal relies on), with their values."""
    arrays = dict(_strip(), patch=np.array([False, True, True, False]))
    v, f, values = glb.patch_mesh(arrays)
    assert len(f) == 2
    got = [tuple(map(tuple, v[face])) for face in f]
    want = [tuple(map(tuple, arrays["vertices"][face])) for face in arrays["faces"][1:3]]
    assert got == want
    used = [1, 2, 3, 4]
    np.testing.assert_array_equal(values["gap"], arrays["gap"][used])


def test_a_patch_mask_of_the_wrong_length_is_refused():
    """patch_mesh: a per-face patch mask must have one entry per face."""
    with pytest.raises(ValueError, match=r"patch mask has shape \(3,\), expected \(4,\)"):
        glb.patch_mesh(dict(_strip(), patch=np.ones(3, bool)))


def test_each_channel_keeps_values_only_on_its_own_kept_faces():
    """patch_mesh: a vertex keeps its curvature only on a face kept in the curvature channel,
    its protrusion only on one kept in the protrusion channel (deviation_kept), falling back to
    curvature_kept when a store has no deviation_kept; gap is not masked."""
    arrays = dict(_strip(), curvature_kept=np.array([True, False, False, False]),
                  deviation_kept=np.array([False, False, False, True]))
    _, _, values = glb.patch_mesh(arrays)
    nan = math.nan
    np.testing.assert_array_equal(values["curvature"], [1, 2, 3, nan, nan, nan])
    np.testing.assert_array_equal(values["protrusion"], [nan, nan, nan, 40, 50, 60])
    np.testing.assert_array_equal(values["gap"], [100, 200, 300, 400, 500, 600])
    older = _strip()
    older["curvature_kept"] = np.array([False, False, False, True])
    _, _, values = glb.patch_mesh(older)
    np.testing.assert_array_equal(values["protrusion"], [nan, nan, nan, 40, 50, 60])


def test_patch_mesh_leaves_the_callers_arrays_as_they_were():
    """patch_mesh masks copies: the arrays it is given (a store's, which are written back or
    reused for other channels) keep their values."""
    arrays = dict(_strip(), curvature_kept=np.array([True, False, False, False]))
    before = {k: np.array(v, copy=True) for k, v in arrays.items()}
    glb.patch_mesh(arrays)
    for key in before:
        np.testing.assert_array_equal(arrays[key], before[key], err_msg=key)


# --- decimate -----------------------------------------------------------------------------------

def _reference_decimate(v, f, values, max_faces):
    """decimate's documented algorithm, written independently: cells of edge s (from the mean
    edge length, x1.1 until the budget holds), floor(v / s) per axis; each cluster is the mean
    of its vertices and of each channel's finite values (NaN where none); faces with a repeated
    vertex and repeated vertex sets are dropped."""
    edges = [np.linalg.norm(v[f[:, (k + 1) % 3]] - v[f[:, k]], axis=1) for k in range(3)]
    s = float(np.mean(np.concatenate(edges)))
    while True:
        cells = [tuple(c) for c in np.floor(v / s).astype(np.int64)]
        index: dict[tuple, int] = {}
        label = np.array([index.setdefault(c, len(index)) for c in cells])
        n = len(index)
        nv = np.array([v[label == k].mean(axis=0) for k in range(n)])
        nvals = {}
        for name, x in values.items():
            out = np.full(n, np.nan)
            for k in range(n):
                finite = x[label == k][np.isfinite(x[label == k])]
                if len(finite):
                    out[k] = finite.mean()
            nvals[name] = out
        seen, faces = set(), []
        for a, b, c in label[f]:
            if len({a, b, c}) < 3 or frozenset((a, b, c)) in seen:
                continue
            seen.add(frozenset((a, b, c)))
            faces.append((a, b, c))
        if len(faces) <= max_faces:
            return nv, np.array(faces), nvals
        s *= 1.1


def _as_sets(v, f, values, digits=6):
    """Order-free form of a mesh: its vertices (with values) and its faces as vertex sets."""
    def key(i):
        return tuple(np.round(v[i], digits)) + tuple(
            round(float(values[n][i]), digits) if np.isfinite(values[n][i]) else None
            for n in sorted(values))
    return sorted(key(i) for i in range(len(v))), sorted(
        tuple(sorted(key(i) for i in face)) for face in f)


@pytest.mark.parametrize("budget", [60, 300])
def test_decimation_is_the_documented_vertex_clustering(budget):
    """decimate follows its docstring exactly (recomputed here): the same clusters (cells of
    edge s on the floor grid, including cells of negative coordinates), the first s of the
    sequence mean-edge * 1.1^k that meets the budget, NaN-ignoring cluster means, and no
    collapsed or repeated faces, on an off-axis ellipsoid centred at the origin."""
    v, f = _sphere(subdivisions=3)
    v = v * [1.0, 0.6, 0.3] + [3.0, -2.0, 1.0]
    rng = np.random.default_rng(1)
    gap = np.where(rng.random(len(v)) < 0.4, np.nan, v[:, 0] / 10.0)
    values = {"gap": gap, "curvature": v[:, 2] / 1e4}
    nv, nf, nvals = glb.decimate(v, f, values, max_faces=budget)
    rv, rf, rvals = _reference_decimate(v, f, values, budget)
    assert len(nf) == len(rf) and len(nv) == len(rv)
    assert _as_sets(nv, nf, nvals) == _as_sets(rv, rf, rvals)
    # Each face has three distinct vertices, and no two faces share their vertex set.
    assert all(len(set(face)) == 3 for face in nf.tolist())
    assert len({frozenset(face) for face in nf.tolist()}) == len(nf)


def test_the_two_sides_of_a_thin_sheet_decimate_to_one_layer_of_faces():
    """decimate drops repeated faces: where the two sides of a sheet thinner than a cell
    collapse onto the same clusters, a face and its reversed twin are one face (the same
    three vertices), as the reference computation keeps them."""
    n, h = 12, 10.0
    grid = np.array([[i * h, j * h] for i in range(n) for j in range(n)])
    top = np.column_stack([grid, np.full(len(grid), 0.5)])
    bottom = np.column_stack([grid, np.full(len(grid), 0.501)])
    v = np.vstack([top, bottom])
    quads = [(i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1)
             for i in range(n - 1) for j in range(n - 1)]
    up = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    f = np.array(up + [(a + len(top), c + len(top), b + len(top)) for a, b, c in up])
    values = {"gap": np.linspace(10.0, 20.0, len(v))}
    nv, nf, nvals = glb.decimate(v, f, values, max_faces=len(f) // 2)
    assert len({frozenset(face) for face in nf.tolist()}) == len(nf)
    rv, rf, rvals = _reference_decimate(v, f, values, len(f) // 2)
    assert _as_sets(nv, nf, nvals) == _as_sets(rv, rf, rvals)


def test_a_mesh_exactly_at_the_budget_is_returned_unchanged():
    """decimate: 'A mesh already within budget is returned unchanged', at the budget too."""
    v, f = _sphere(subdivisions=1)
    values = {"gap": np.arange(len(v), dtype=float)}
    nv, nf, nvals = glb.decimate(v, f, values, max_faces=len(f))
    np.testing.assert_array_equal(nv, v)
    np.testing.assert_array_equal(nf, f)
    np.testing.assert_array_equal(nvals["gap"], values["gap"])


def test_a_budget_of_no_faces_is_refused():
    """decimate: the face budget should be at least 1."""
    v, f = _sphere(subdivisions=1)
    with pytest.raises(ValueError, match="Invalid face budget 0"):
        glb.decimate(v, f, {}, max_faces=0)


# --- gallery: colour ranges, cell ids, assets ---------------------------------------------------

def test_a_collapsed_range_is_widened_upward_by_one_working_voxel():
    """gallery: a gap range that collapses to a point is widened upward by one working voxel
    (voxel_nm) and says so; a symmetric channel whose p90 is zero gets a span about zero; a
    range that does not collapse is not widened."""
    from sitegen.render.gallery import channel_range

    row = {"gap_p50_nm": 16.0, "gap_clim_lo_nm": 16.0, "gap_clim_hi_nm": 16.0, "voxel_nm": 8.0,
           "abs_curvature_p90_nm-1": 0.0, "abs_deviation_p90_nm": 2.5}
    assert channel_range(row, "gap") == (16.0, 24.0, "gap_clim_lo_nm", "gap_clim_hi_nm", True)
    lo, hi, lo_col, hi_col, widened = channel_range(row, "curvature")
    assert widened and hi > 0 and lo == -hi and lo_col is None
    assert channel_range(row, "protrusion") == (-2.5, 2.5, None, "abs_deviation_p90_nm", False)
    wide = dict(row, gap_clim_hi_nm=40.0)
    assert channel_range(wide, "gap") == (16.0, 40.0, "gap_clim_lo_nm", "gap_clim_hi_nm", False)


def test_a_cell_id_is_read_exactly_or_not_at_all():
    """gallery._whole: ids are exact ints up to 2^63 (beyond a float's 2^53); a whole number
    given as a float or a string reads as that int; a fractional value names no cell."""
    from sitegen.render.gallery import _whole

    assert _whole(2**62 + 9) == 2**62 + 9
    assert _whole(np.uint64(2**63 + 5)) == 2**63 + 5
    assert _whole(7.0) == 7 and _whole("12") == 12
    assert _whole(3.5) is None and _whole(None) is None and _whole(math.nan) is None


def test_a_channel_without_a_range_is_grey_on_every_vertex():
    """channel_meshes: a channel without a finite range (no kept gap) is drawn grey, even
    where its vertices hold values."""
    from sitegen.render.gallery import channel_meshes

    v, f = _sphere(subdivisions=2)
    arrays = {"vertices": v, "faces": f, "curvature": v[:, 0] / 4e4, "protrusion": v[:, 1] / 100,
              "gap": 20.0 + np.abs(v[:, 2]) / 10}
    row = {"abs_curvature_p90_nm-1": 0.008, "abs_deviation_p90_nm": 3.0, "gap_p50_nm": math.nan,
           "gap_clim_lo_nm": 0.0, "gap_clim_hi_nm": 120.0}
    meshes = channel_meshes(arrays, row, face_budget=10_000)
    assert np.allclose(meshes["gap"].colours, glb.NEUTRAL_SRGB)
    assert not np.allclose(meshes["curvature"].colours, glb.NEUTRAL_SRGB)


class _Store:
    """The part of a Store that build_crop_assets reads: one crop's arrays, no cells.npz."""

    manifest_path = Path("manifest.json")

    def __init__(self, arrays):
        self.arrays = arrays

    def read_arrays(self, crop, name="mesh"):
        if name != "mesh":
            raise StoreError(f"crops/{crop}/{name}.npz: file not found")
        return self.arrays


def test_the_crop_assets_link_the_sites_meshes_by_a_clean_url(tmp_path):
    """build_crop_assets: the link's mesh source is '<site>/neuroglancer/<crop>' with one slash
    between, for a site URL given with its trailing slash (as SITEGEN_SITE_URL is written), and
    the cells layer selects the meshes' segment (the analysed cell) even where the crop's
    geometry names no cells; the mesh folder holds that segment."""
    from sitegen.render.gallery import build_crop_assets

    v, f = _sphere(subdivisions=2)
    arrays = {"vertices": v, "faces": f, "curvature": v[:, 0] / 4e4, "protrusion": v[:, 1] / 100,
              "gap": 20.0 + np.abs(v[:, 2]) / 10}
    row = {"cell_id": 4, "abs_curvature_p90_nm-1": 0.008, "abs_deviation_p90_nm": 3.0,
           "gap_p50_nm": 30.0, "gap_clim_lo_nm": 16.0, "gap_clim_hi_nm": 80.0, "voxel_nm": 16.0}
    entry = SimpleNamespace(crop="crop7", dataset="phantom_x", source="phantom:sphere")
    assets = build_crop_assets(store=_Store(arrays), entry=entry, row=row, manifest_entry=None,
                               out_dir=tmp_path, site_base_url="https://user.github.io/repo/")
    cells = _layer(_state(assets.neuroglancer_url), "cells")
    assert _urls(cells) == ["precomputed://https://user.github.io/repo/neuroglancer/crop7"]
    assert cells["segments"] == ["4"] and cells["segmentColors"] == {"4": ng.ANALYSED_COLOUR}
    assert json.loads((tmp_path / "neuroglancer" / "crop7" / "4:0").read_text()) == {
        "fragments": ["4.frag"]}
