"""The build keeps the store in step with the catalog: relabelled, removed and failing crops."""

from __future__ import annotations

import contextlib
import re
import shutil
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sitegen import build as build_mod
from sitegen import freshness, recording
from sitegen import phantoms
from sitegen.errors import CropReadError
from sitegen.check import check
from sitegen.cli import main
from sitegen.config import load_config
from sitegen.store import Store

ROOT = Path(__file__).resolve().parents[1]
HEADER = "crop,dataset,tissue,prep,region_group,anatomy,source\n"
BALL = "phantom:sphere?radius_nm={r}&margin_nm=32&voxel_nm=16"
#: A ball pressed into a second cell: a crop of two cells, with a gap to read (a ball alone is
#: a lone cell, whose g is n/a).
PRESSED_BALL = "phantom:sphere_contact?radius_nm={r}&margin_nm=32&voxel_nm=16"


def _project(tmp_path, rows):
    (tmp_path / "crops.csv").write_text(HEADER + "".join(rows))
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\ncatalog = "crops.csv"\nphantom_cache = "cache"\n')
    return cfg


def _build(cfg, *extra):
    return main(["build", "--config", str(cfg), *extra])


def test_the_build_says_how_to_serve_this_project(tmp_path, capsys, monkeypatch):
    """The build's last line names the serve command for what it built: with its --config
    where that is not ./sitegen.toml (a plain `sitegen serve` served the project beside it),
    and --render-only after a render-only build (the study's crops are not read from here)."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert _build(cfg) == 0
    assert f"or `sitegen serve --config {cfg.resolve()}`)" in capsys.readouterr().err
    assert _build(cfg, "--render-only") == 0
    assert f"or `sitegen serve --render-only --config {cfg.resolve()}`)" in capsys.readouterr().err
    monkeypatch.chdir(cfg.parent)
    assert _build(cfg, "--render-only") == 0
    assert "or `sitegen serve --render-only`)" in capsys.readouterr().err


def test_relabelling_and_removing_crops_follow_the_catalog(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    before = store.read_per_crop().set_index("crop")
    mesh = store.crop_file("crop2", "mesh.npz").stat()
    # A full build measures the method's own figures too (the Methods page quotes them).
    assert store.read_manifest()["store"]["measurements"]["figures"]

    # crop2 becomes a Kidney crop: no re-analysis (labels do not enter it), but a new group.
    (tmp_path / "crops.csv").write_text(HEADER + rows[0] + rows[1].replace("Liver", "Kidney"))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "analysis: 0 stale crop(s), 2 fresh" in err
    assert "relabelled from the catalog: crop2.tissue" in err
    after = store.read_per_crop().set_index("crop")
    assert after.loc["crop2", "tissue"] == "Kidney"
    assert after.loc["crop2", "abs_curvature_p50_nm-1"] == before.loc["crop2", "abs_curvature_p50_nm-1"]
    # Not re-analysed: its arrays are the same file (atomic rewrites would give a new inode).
    again = store.crop_file("crop2", "mesh.npz").stat()
    assert (again.st_ino, again.st_mtime_ns) == (mesh.st_ino, mesh.st_mtime_ns)
    assert set(store.read_table("overall")["tissue"]) == {"Liver", "Kidney"}
    assert check(load_config(cfg)) == []

    # crop1 leaves the catalog: its row, arrays and manifest entry leave the published store,
    # whole, for set_aside/ (nothing is deleted).
    mesh1 = store.crop_file("crop1", "mesh.npz").stat()
    row1 = before.loc["crop1"]
    (tmp_path / "crops.csv").write_text(HEADER + rows[1].replace("Liver", "Kidney"))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert re.search(r"set aside 1 crop\(s\) the catalog does not list, in .*: crop1$", err, re.M)
    assert list(store.read_per_crop()["crop"]) == ["crop2"]
    assert "crop1" not in store.read_manifest()["crops"]
    assert store.list_crops() == ["crop2"]
    assert int(store.read_table("overall")["n_crops"].sum()) == 1
    assert check(load_config(cfg)) == []
    aside = store.set_aside
    assert list(aside.read_per_crop()["crop"]) == ["crop1"]
    assert aside.list_crops() == ["crop1"] and "crop1" in aside.read_manifest()["crops"]

    # Listed again, it comes back as it was and is not analysed again: the same mesh file.
    (tmp_path / "crops.csv").write_text(HEADER + rows[0] + rows[1].replace("Liver", "Kidney"))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "brought back from" in err and "analysis: 0 stale crop(s), 2 fresh" in err
    back = store.crop_file("crop1", "mesh.npz").stat()
    assert (back.st_ino, back.st_mtime_ns) == (mesh1.st_ino, mesh1.st_mtime_ns)
    pd.testing.assert_series_equal(store.read_per_crop().set_index("crop").loc["crop1"], row1)
    assert aside.crops_held() == set()
    assert check(load_config(cfg)) == []


def test_pieces_are_counted_past_what_16_bit_labels_hold():
    """_pieces labels in 16 bits where the count fits and in wider integers where it does not:
    both agree with scipy's own count in its default labels (here 2, then 50^3 = 125,000 lone
    voxels, more than 65,535)."""
    from scipy import ndimage

    from sitegen.build import _pieces

    two = np.zeros((20, 20, 20), np.uint32)
    two[2:8, 2:8, 2:8] = 1
    two[12:18, 12:18, 12:18] = 1
    apart = np.zeros((100, 100, 100), np.uint64)
    apart[::2, ::2, ::2] = 7
    assert _pieces(two) == ndimage.label(two)[1] == 2
    assert _pieces(apart) == ndimage.label(apart)[1] == 125_000


def test_one_cell_id_in_separate_pieces_is_said_to_look_like_a_semantic_mask(tmp_path, capsys):
    """A 'cell' class that writes every cell as id 1 (a semantic mask) is analysed as one cell
    spanning the crop, with no gap: the build warns, counting its pieces (here those of the
    phantom's six cells, which ECS keeps apart). A lone ball (one piece) and a ball pressed into a second
    cell get no warning."""
    from sitegen import phantoms

    ph = phantoms.make("packed_cells", n_cells=6, size_nm=640.0, gap_nm=48.0, voxel_nm=16.0,
                       seed=2)
    semantic = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop3", levels=1,
                                   classes={"cell": (ph.cells > 0).astype(np.uint32),
                                            "ecs": ph.ecs.astype(np.uint8)})
    from scipy import ndimage

    # The cells' pieces, cell by cell (one may be cut in two by the crop); ECS keeps the cells
    # apart, so the mask of them all has as many.
    pieces = sum(ndimage.label(ph.cells == i)[1] for i in np.unique(ph.cells) if i)
    assert pieces >= 6
    # The same cells as instance labels, one id each: no warning (the pressed ball is one
    # piece per id too, but a single piece could not tell a count of pieces from one of ids).
    instances = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop4", levels=1)
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-2,Liver,Rapid HPF,,b,{PRESSED_BALL.format(r=128)}\n",
            f"crop3,ds,Liver,Rapid HPF,,b,{semantic}\n",
            f"crop4,ds,Liver,Rapid HPF,,b,{instances}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    said = [line for line in err.splitlines() if "warning" in line]
    warned = [f"  crop3: warning: its cell labels hold one id only (1), in {pieces} "
              "separate pieces, so it is analysed as one cell with no gap g (bd-clip 1): "
              "its 'cell' class may be a semantic mask (one id for every cell) rather than "
              "instance labels (one id per cell), which Metric 8 needs"]
    assert said == warned
    per_crop = Store(tmp_path / "results").read_per_crop().set_index("crop")
    assert per_crop["n_cells"].to_dict() == {"crop1": 1, "crop2": 2, "crop3": 1, "crop4": 6}
    # The next build finds every crop fresh and says the same, from the store's record: a build
    # on a cached store warns as one on an empty one, so --strict fails both.
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "analysis: 0 stale crop(s), 4 fresh" in err
    assert [line for line in err.splitlines() if "warning" in line] == warned
    assert "analysis: 1 fresh crop(s) warned when they were analysed, and still do:" in err
    assert _build(cfg, "--strict") == 1


def test_a_narrower_catalog_for_one_run_loses_nothing(tmp_path, capsys):
    """A one-run --catalog (here with --render-only, which takes the store as it is) shows
    only its crops, and the next build with the project's catalog has every crop back, fresh."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    before = store.read_per_crop()
    (tmp_path / "one.csv").write_text(HEADER + rows[1])
    assert _build(cfg, "--render-only", "--catalog", str(tmp_path / "one.csv")) == 0
    assert list(store.read_per_crop()["crop"]) == ["crop2"]
    assert "crop1" not in (tmp_path / "site" / "gallery.html").read_text()
    assert "crop2" in (tmp_path / "site" / "gallery.html").read_text()
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 0 stale crop(s), 2 fresh" in capsys.readouterr().err
    pd.testing.assert_frame_equal(store.read_per_crop().sort_values("crop", ignore_index=True),
                                  before.sort_values("crop", ignore_index=True))
    assert check(load_config(cfg)) == []


def test_a_change_of_parameters_or_analysis_code_makes_every_crop_stale(tmp_path, capsys,
                                                                       monkeypatch):
    """The store must never republish numbers computed with other parameters or other code:
    either makes every crop stale, the parameters' results differ, and the next build with
    nothing changed finds all fresh again."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    before = store.read_per_crop().set_index("crop")
    # A row the manifest has no entry for, beside one it has: its provenance is unknown.
    manifest = store.read_manifest()
    kept = manifest["crops"].pop("crop1")
    store.write_manifest(manifest)
    assert any("no entry for 1 crop(s) (crop1)" in line for line in check(load_config(cfg)))
    manifest["crops"]["crop1"] = kept
    store.write_manifest(manifest)

    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 2 stale crop(s), 0 fresh" in capsys.readouterr().err
    after = store.read_per_crop().set_index("crop")
    # sigma_d sets the protrusion smoothing and the trim: the protrusion figures move.
    assert (after["abs_deviation_p50_nm"] != before["abs_deviation_p50_nm"]).all()
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 0 stale crop(s), 2 fresh" in capsys.readouterr().err

    monkeypatch.setattr(freshness, "code_version", lambda: "0+analysis.changed")
    # check names the cause before the rebuild: the code the crops were computed by.
    assert any("2 crop(s) were computed with code_version = " in line and "0+analysis.changed"
               in line for line in check(load_config(cfg)))
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 2 stale crop(s), 0 fresh" in capsys.readouterr().err
    assert {e["code_version"] for e in store.read_manifest()["crops"].values()} == {
        "0+analysis.changed"}


def test_a_crop_that_fails_its_reanalysis_is_not_published_with_old_results(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    # crop2's source moves somewhere that does not exist: stale, and its analysis fails.
    (tmp_path / "crops.csv").write_text(HEADER + rows[0] + f"crop2,ph-1,Liver,Rapid HPF,,b,{tmp_path}/gone/crop2\n")
    capsys.readouterr()
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert "crop2: FAILED:" in err
    store = Store(tmp_path / "results")
    assert (f"crop2: its earlier results no longer match and are set aside in "
            f"{store.set_aside.root}, out of the site and the paper") in err
    # The closing warning says why crop2 is missing: it failed here, not "was not analysed".
    assert "1 of the catalog's 2 crops has no results in the store" in err
    assert "1 failed in this build" in err and "were not analysed" not in err
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
    assert int(store.read_table("overall")["n_crops"].sum()) == 1
    # Set aside, not deleted. A build that does not analyse crop2 (render-only, or --crop for
    # another crop) leaves it there: it would publish the results the failed build withdrew.
    assert list(store.set_aside.read_per_crop()["crop"]) == ["crop2"]
    for extra in (["--render-only"], ["--crop", "crop1"]):
        assert _build(cfg, *extra) == 0
        err = capsys.readouterr().err
        assert "1 crop(s) whose re-analysis failed stay set aside" in err and "brought back" not in err
        assert list(store.read_per_crop()["crop"]) == ["crop1"]
        assert not (tmp_path / "site" / "crops" / "crop2.html").exists()
    # check names it as missing, and says where its results are kept.
    assert any("1 catalog crop(s) have no row (crop2)" in line and "1 of them failed their "
               f"re-analysis and are kept in {store.set_aside.root} until a build analyses them "
               "(crop2)" in line for line in check(load_config(cfg)))
    # The catalog put back as it was: crop2 comes back, fresh again, unanalysed.
    (tmp_path / "crops.csv").write_text(HEADER + "".join(rows))
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "brought back from" in err and "analysis: 0 stale crop(s), 2 fresh" in err
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert int(store.read_table("overall")["n_crops"].sum()) == 2
    assert check(load_config(cfg)) == []


def _build_then_lose_both_crops(tmp_path, radii, anatomies):
    """A project of two phantom balls (a Chemical and a Rapid HPF crop) built once, then its
    catalog pointed at folders that do not exist: the second build fails both crops, sets their
    results aside and exits 2 (nothing is left to render). Returns the configuration's path."""
    rows = [f"crop{i},ph-1,Liver,{prep},,{a},{BALL.format(r=r)}\n"
            for i, prep, r, a in zip((1, 2), ("Chemical", "Rapid HPF"), radii, anatomies)]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    (tmp_path / "crops.csv").write_text(HEADER + "".join(
        f"crop{i},ph-1,Liver,{prep},,a,{tmp_path}/gone/crop{i}\n"
        for i, prep in ((1, "Chemical"), (2, "Rapid HPF"))))
    assert _build(cfg) == 2
    return cfg


def test_check_after_a_build_that_set_every_crop_aside_says_why_in_few_lines(tmp_path):
    """Both crops fail their re-analysis (their data is gone) and are set aside, and the site
    and the paper are left as they were: check leads with the store's line naming both, and
    each stale output's line tells the removed crops by folder, not file by file."""
    cfg = _build_then_lose_both_crops(tmp_path, (96, 128), ("a", "b"))
    lines = check(load_config(cfg))
    assert "2 of them failed their re-analysis and are kept in" in lines[0]
    assert "until a build analyses them (crop1, crop2); `sitegen build" in lines[0]
    for what in ("site", "paper"):
        stale = [line for line in lines if line.startswith(f"{what} ") and "is stale" in line]
        assert len(stale) == 1
        assert "crops/crop1/ removed (" in stale[0] and "crops/crop2/ removed (" in stale[0]
        assert "crops/crop1/mesh.npz" not in stale[0]
    assert len(lines) <= 16, "\n".join(lines)


def test_a_failed_crop_with_an_entry_but_no_row_leaves_no_entry_and_nothing_set_aside(tmp_path):
    """A manifest entry without its row (an interrupted write) holds nothing to keep: a failed
    re-analysis removes the entry and sets nothing aside."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    per_crop = store.read_per_crop()
    store.write_per_crop(per_crop[per_crop["crop"] != "crop2"].reset_index(drop=True))
    assert "crop2" in store.read_manifest()["crops"]
    (tmp_path / "crops.csv").write_text(
        HEADER + rows[0] + f"crop2,ph-1,Liver,Rapid HPF,,b,{tmp_path}/gone/crop2\n")
    assert _build(cfg) == 1
    assert "crop2" not in store.read_manifest().get("crops", {})
    assert "crop2" not in store.set_aside.crops_held()
    assert not (store.set_aside.has_per_crop()
                and "crop2" in set(store.set_aside.read_per_crop()["crop"]))


def test_a_configuration_typo_that_fails_every_crop_costs_no_results(tmp_path, capsys):
    """A mistyped [data] scale fails every crop alike. It used to remove every crop's results
    and stop with 'the store holds no earlier results', leaving tables/ with the numbers of
    the crops it had removed. The results are set aside, the tables describe what the store
    now publishes (nothing), and the configuration put right takes them all back unanalysed."""
    from sitegen.phantoms import make, write_crop

    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    rows = []
    for crop in ("crop1", "crop2"):
        path = write_crop(ball, tmp_path / "data", dataset="ph-1", crop=crop)
        rows.append(f"{crop},ph-1,Liver,Chemical,,a,{path}\n")
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    before = store.read_per_crop().set_index("crop")
    text = cfg.read_text()
    cfg.write_text(text + '\n[data]\nscale = "s9"\n')
    capsys.readouterr()
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    # One reason, said once, without each crop's path in front of it.
    assert ("all 2 crops failed, every one for the same reason: class 'cell': no multiscales "
            "dataset 's9' (has s0, s1; the level read is [data] scale) (crop1, crop2) and no "
            "crop has results that match this build's catalog, parameters and code") in err
    # The site and the paper of the first build are kept, and said to show what was withdrawn.
    assert (f"the site in {tmp_path / 'site'} and the paper in {tmp_path / 'paper' / 'generated'} still show "
            "the earlier results, until a build that succeeds renders them again") in err
    assert store.read_per_crop().empty
    assert int(store.read_table("overall")["n_crops"].sum()) == 0
    assert sorted(store.set_aside.read_per_crop()["crop"]) == ["crop1", "crop2"]

    cfg.write_text(text)
    assert _build(cfg) == 0
    assert "analysis: 0 stale crop(s), 2 fresh" in capsys.readouterr().err
    after = store.read_per_crop().set_index("crop")
    assert after["patch_faces"].to_dict() == before["patch_faces"].to_dict()
    assert check(load_config(cfg)) == []


def test_imported_rows_are_kept_when_their_crops_cannot_be_read(tmp_path, capsys):
    """A store seeded with published rows (no manifest) keeps them when a full build cannot
    reach the crops, and says so: the shipped study example survives an offline full build."""
    published = pd.read_csv(ROOT / "reference" / "ecs-analysis" / "results"
                            / "membrane_topology_per_crop.csv", keep_default_na=False)
    seed = published[published["crop"].isin(["crop1033", "crop1034"])]
    results = tmp_path / "results"
    results.mkdir()
    seed.to_csv(results / "membrane_topology_per_crop.csv", index=False)
    lines = [f"{r.crop},jrc_mus-cortex-3,{r.tissue},{r.prep},{r.region_group},\"{r.anatomy}\","
             f"{tmp_path}/offline/{r.crop}\n" for r in seed.itertuples()]
    cfg = _project(tmp_path, lines)
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    for crop in ("crop1033", "crop1034"):
        assert f"{crop}: keeps its imported row (not computed by this store)" in err
    assert sorted(Store(results).read_per_crop()["crop"]) == ["crop1033", "crop1034"]


def test_parallel_build_writes_the_same_files_as_the_serial_one(tmp_path, monkeypatch):
    """Two processes store the crops as they finish (here crop1, the largest, likely last), one
    stores them in the catalog's order: the store's tables, the paper's files, the site's
    figures and downloads are the same bytes, and its pages differ only in their build time."""
    import re

    rows = [f"crop{i},ph-1,Liver,{'Chemical' if i % 2 else 'Rapid HPF'},,a,"
            f"{BALL.format(r=80 + 16 * (4 - i))}\n" for i in range(1, 4)]
    (tmp_path / "serial").mkdir()
    (tmp_path / "parallel").mkdir()
    serial = _project(tmp_path / "serial", rows)
    parallel = _project(tmp_path / "parallel", rows)
    assert _build(serial) == 0
    pools = []

    class CountingPool(build_mod.ProcessPoolExecutor):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            pools.append(kwargs.get("max_workers"))

    monkeypatch.setattr(build_mod, "ProcessPoolExecutor", CountingPool)
    assert _build(parallel, "--workers", "2") == 0
    assert pools == [2]  # the crops really went through a pool of two processes

    def files(project: Path) -> dict[str, bytes]:
        # What names its own folder or a time: the manifest (timings, absolute sources), the
        # stamps and quantities.json (the store's absolute path), the build lock.
        skip = {"manifest.json", "sitegen-stamp.json", "quantities.json", ".build.lock"}
        out = {}
        for folder in ("results", "paper/generated", "site"):
            for path in sorted((project / folder).rglob("*")):
                if path.is_file() and path.name not in skip:
                    data = path.read_bytes()
                    if path.suffix == ".html":
                        data = re.sub(rb"Built [^<]*\.", b"Built (time).", data)
                    out[path.relative_to(project).as_posix()] = data
        return out

    a, b = files(tmp_path / "serial"), files(tmp_path / "parallel")
    assert sorted(a) == sorted(b)
    assert [name for name in a if a[name] != b[name]] == []
    assert any(name.startswith("site/figures/") for name in a)
    assert Store(tmp_path / "parallel" / "results").read_per_crop()["crop"].tolist() == [
        "crop1", "crop2", "crop3"]


def test_the_wider_suite_follows_each_crop_through_the_store(tmp_path, capsys):
    """Each analysed crop gets its suite rows (native and matched), they land in suite/ under
    the catalog's labels, a crop without them is stale, and a removed crop leaves suite/."""
    from sitegen.analysis.suite import suite_rows
    from sitegen.io import open_crop
    from sitegen.schema import SUITE_COLUMNS

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    computed = list(SUITE_COLUMNS)
    assert store.list_suite() == sorted(computed)
    # The stored rows are the suite of the crop as read (an independent call on the same crop).
    config = load_config(cfg)
    source = build_mod.locate(config, config.load_catalog(),
                              config.load_catalog()["crop2"])
    crop = open_crop(source)
    direct = suite_rows(crop.cells, crop.ecs, crop.voxel_size_nm)
    table = store.read_suite("native_sa_v").set_index("crop")
    assert table.loc["crop2", "sa_v_ecs_per_nm"] == direct["native_sa_v"]["sa_v_ecs_per_nm"]
    assert table.loc["crop2", "prep"] == "Rapid HPF"
    assert list(store.read_suite("matched_voronoi_gap")["analysis_voxel_nm"]) == [16.0, 16.0]
    assert "suite_stats_native" in store.list_tables() and "consilience" in store.list_tables()

    # A crop whose suite file is gone is stale: analysed again, and its rows come back.
    store.crop_file("crop1", "suite.json").unlink()
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 1 stale crop(s), 1 fresh" in capsys.readouterr().err
    assert store.read_crop_suite("crop1") is not None

    # So is one whose suite file or mesh archive is damaged (cut short): it once stopped every
    # later build with "not readable JSON".
    for name in ("suite.json", "mesh.npz"):
        path = store.crop_file("crop1", name)
        path.write_bytes(path.read_bytes()[:40])
        capsys.readouterr()
        assert _build(cfg) == 0, name
        assert "analysis: 1 stale crop(s), 1 fresh" in capsys.readouterr().err, name
        assert store.read_crop_suite("crop1") is not None and store.read_arrays("crop1")

    # A removed crop leaves the suite tables too; a relabelled one changes group there.
    (tmp_path / "crops.csv").write_text(HEADER + rows[1].replace("Liver", "Kidney"))
    assert _build(cfg) == 0
    for name in computed:
        frame = store.read_suite(name)
        assert list(frame["crop"]) == ["crop2"] and list(frame["tissue"]) == ["Kidney"], name
    assert check(load_config(cfg)) == []


@pytest.mark.parametrize("tissues,region,message", [
    # 'Cortex' and 'cortex' would give one macro \CortexChemicalN: found at render time, after
    # the whole analysis, it once failed the paper for every crop.
    (("Cortex", "cortex"), "", "row 3 (crop2): field 'tissue': 'cortex' and 'Cortex' (row 2) "
                               "read alike in the paper's macros (Cortex)"),
    # So would region groups 'Apical' and 'apical'.
    (("Kidney", "Kidney"), "apical|Apical", "row 3 (crop2): field 'region_group': 'Apical' and "
                                            "'apical' (row 2) read alike in the paper's macros"),
    # And, across the fields, tissue 'Liver' with group 'Zone A' and tissue 'LiverZone' with
    # group 'A': both groups' macros start \LiverZoneA.
    (("Liver", "LiverZone"), "Zone A|A",
     "row 3 (crop2): tissue 'LiverZone' with region group 'A' and tissue 'Liver' with region "
     "group 'Zone A' (row 2) read alike in the paper's macros (LiverZoneA...)"),
    # And a tissue whose name is another tissue's with its group: 'LiverZone' (no group) and
    # 'Liver' with 'Zone' share the stem \LiverZone.
    (("Liver", "LiverZone"), "Zone|", "row 3 (crop2): tissue 'LiverZone' and tissue 'Liver' "
                                      "with region group 'Zone' (row 2) read alike"),
])
def test_catalog_labels_that_cannot_be_told_apart_stop_the_build_before_any_analysis(
        tmp_path, capsys, tissues, region, message):
    regions = (region.split("|") * 2)[:2] if region else ("", "")
    rows = [f"crop1,ph-1,{tissues[0]},Chemical,{regions[0]},a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,{tissues[1]},Rapid HPF,{regions[1]},a,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "results" / "membrane_topology_per_crop.csv").exists()


def test_two_tissues_may_name_a_region_group_alike_and_are_never_pooled(tmp_path):
    """README: 'A region group is named within its tissue: two tissues may use one name, and
    their crops are never pooled.' The build refused such a catalog (a check from before the
    statistics keyed region groups by their tissue). Each tissue's 'Interstitial' is its own
    group in the per-region table, its own macros in the paper, and the result checks clean."""
    rows = [f"crop{i},ph-1,{tissue},{prep},Interstitial,a,{BALL.format(r=96 + 16 * i)}\n"
            for i, (tissue, prep) in enumerate([("Heart", "Chemical"), ("Heart", "Rapid HPF"),
                                                ("Kidney", "Chemical"), ("Kidney", "Rapid HPF")],
                                               start=1)]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    by_region = store.read_table("region_matched")
    assert sorted(zip(by_region["tissue"], by_region["region_group"], by_region["prep"])) == [
        (t, "Interstitial", p) for t in ("Heart", "Kidney") for p in ("Chemical", "Rapid HPF")]
    assert list(by_region["n_crops"]) == [1, 1, 1, 1]
    numbers = (tmp_path / "paper" / "generated" / "numbers.tex").read_text()
    assert "\\HeartInterstitialChemicalN" in numbers and "\\KidneyInterstitialChemicalN" in numbers
    # The gallery's region filter offers each group with its tissue, as the statistics name
    # them: one "Interstitial" option showed both tissues' crops together.
    gallery = (tmp_path / "site" / "gallery.html").read_text(encoding="utf-8")
    import re

    options = re.search(r'<select id="filter-region".*?</select>', gallery).group(0)
    assert re.findall(r'<option value="([^"]+)"', options) == ["Interstitial (Heart)",
                                                               "Interstitial (Kidney)"]
    cards = dict(re.findall(r'data-crop="(crop\d)"[^>]*data-region="([^"]*)"', gallery))
    assert cards == {"crop1": "Interstitial (Heart)", "crop2": "Interstitial (Heart)",
                     "crop3": "Interstitial (Kidney)", "crop4": "Interstitial (Kidney)"}
    assert check(load_config(cfg)) == []


def test_a_site_folder_that_is_not_a_site_is_never_replaced(tmp_path, capsys):
    """The site folder is replaced as a whole. Pointed at a folder of a user's files, at the
    store's parent, or at the store itself, the build refuses before any analysis, naming the
    path and why, and every file stays where it was."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "my_notes.txt").write_text("keep")
    assert _build(cfg, "--site", str(notes)) == 2
    err = capsys.readouterr().err
    assert f"--site {notes}: the folder holds files sitegen did not write" in err
    assert "'my_notes.txt'" in err
    assert (notes / "my_notes.txt").read_text() == "keep"
    assert not (tmp_path / "results").exists()  # refused before the analysis

    # A good build, then a site folder that would swallow the store (or be it).
    assert _build(cfg) == 0
    capsys.readouterr()
    for site in (tmp_path, tmp_path / "results"):
        assert _build(cfg, "--site", str(site), "--render-only") == 2
        err = capsys.readouterr().err
        assert f"--site {site}: the site folder is replaced as a whole" in err
        assert Store(tmp_path / "results").read_per_crop()["crop"].tolist() == ["crop1"]
    # The build's own site (stamped) is replaced as before.
    assert _build(cfg, "--render-only") == 0


_ANALYZE_JOB = build_mod._analyze_job


def _job_that_kills_its_worker_on_crop2(args):
    # Stands in for a crop that gets its process killed (for memory, say): no exception, the
    # process is simply gone, which breaks the whole process pool.
    import os

    if args[2].crop == "crop2":
        os._exit(137)
    return _ANALYZE_JOB(args)


def test_a_dying_worker_fails_its_own_crop_only_and_keeps_valid_results(tmp_path, monkeypatch, capsys):
    """One worker that dies used to fail every crop still queued and then delete their earlier
    results as 'no longer matching'. Now the crops the broken pool took down run again, one
    process each, only the culprit fails, and under --force its earlier results, which still
    match its inputs, parameters and code, stay in the store."""
    rows = [f"crop{i},ph-1,Liver,{'Chemical' if i % 2 else 'Rapid HPF'},,a,{BALL.format(r=80 + 16 * i)}\n"
            for i in range(1, 5)]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    before = Store(tmp_path / "results").read_per_crop().set_index("crop")
    capsys.readouterr()

    monkeypatch.setattr(build_mod, "_analyze_job", _job_that_kills_its_worker_on_crop2)
    assert _build(cfg, "--workers", "2", "--force") == 1
    err = capsys.readouterr().err
    assert "crop2: FAILED: its worker process died" in err
    assert ("crop2: keeps its earlier results, which still match its source, parameters and "
            "code: only this --force re-run of it failed") in err
    for crop in ("crop1", "crop3", "crop4"):
        assert f"{crop}: FAILED" not in err
    after = Store(tmp_path / "results").read_per_crop().set_index("crop")
    assert sorted(after.index) == ["crop1", "crop2", "crop3", "crop4"]
    assert after.loc["crop2", "patch_faces"] == before.loc["crop2", "patch_faces"]
    assert check(load_config(cfg)) == []


def test_when_every_crop_fails_the_build_says_so(tmp_path, capsys):
    # It used to end with "nothing to aggregate (run a build without --render-only first)".
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{tmp_path}/nowhere/crop1\n",
            f"crop2,ph-1,Liver,Rapid HPF,,a,{tmp_path}/nowhere/crop2\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    assert "crop1: FAILED: " in err and "crop2: FAILED: " in err
    assert ("all 2 crops failed, every one for the same reason: no such crop (the folder does "
            "not exist) (crop1, crop2) and no crop has results that match this build's catalog, "
            "parameters and code, so there is nothing to render") in err
    assert "--render-only" not in err
    assert "still show the earlier results" not in err   # no site or paper was rendered before
    # Nothing went through, so nothing is left: no store of the method's figures alone (they
    # are not measured), no lock file, no folder. A store that was there before stays.
    assert "measuring the pipeline" not in err
    assert not (tmp_path / "results").exists()
    (tmp_path / "results").mkdir()
    assert _build(cfg) == 2
    assert [p.name for p in (tmp_path / "results").iterdir()] == [".build.lock"]


def test_after_every_crop_failed_a_render_keeps_the_site_and_paper_it_would_empty(tmp_path,
                                                                                  capsys):
    """A build whose every crop failed sets their earlier results aside and keeps the site and
    the paper it had rendered. `sitegen paper` and `build --render-only` then refused nothing:
    they rewrote both from the store of no crop (\\NCrops 0, exit 0). Now they refuse as the
    build did, name the crops set aside, and leave every file as it was."""
    cfg = _build_then_lose_both_crops(tmp_path, (96, 112), ("a", "a"))
    assert Store(tmp_path / "results").read_per_crop().empty
    rendered = {p: p.read_bytes() for folder in ("site", "paper/generated")
                for p in (tmp_path / folder).rglob("*") if p.is_file()}
    assert any(p.name == "numbers.tex" for p in rendered) and len(rendered) > 20
    capsys.readouterr()
    for argv, what in ((["paper", "--config", str(cfg)], f"the paper in {tmp_path}/paper/generated"),
                       (["build", "--config", str(cfg), "--render-only"], "the site and the paper")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert (f"holds no crop's results (set aside in {tmp_path}/results/set_aside: crop1, "
                "crop2, whose results no longer match their source, parameters or code), so "
                f"there is nothing to render; {what} keeps what it shows") in err, err
        after = {p: p.read_bytes() for folder in ("site", "paper/generated")
                 for p in (tmp_path / folder).rglob("*") if p.is_file()}
        assert after == rendered, argv


def test_crops_failing_for_one_reason_are_grouped_under_it(tmp_path, capsys):
    """Two crops missing and one that reads: each failure keeps its own line as it happens, and
    the end of the log says once what the two share, without their paths in front of it."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{tmp_path}/nowhere/crop1\n",
            f"crop2,ph-1,Liver,Rapid HPF,,a,{tmp_path}/nowhere/crop2\n",
            f"crop3,ph-1,Liver,Rapid HPF,,a,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert f"crop1: FAILED: {tmp_path}/nowhere/crop1: no such crop" in err
    assert err.rstrip().endswith(
        "2 of 3 crops failed: crop1, crop2\n"
        "  2 of them for one reason: no such crop (the folder does not exist) (crop1, crop2)")


def test_a_relative_source_that_is_missing_says_where_it_was_taken_from(tmp_path, capsys):
    """A relative path written from the user's folder, not the catalog's, reads as a missing
    crop: the error says a relative source is taken from the catalog's folder (naming it), in
    words that name no crop, so two such crops are still one reason in the summary; the
    summary's hint names a source to put right before a crop that can never be analysed."""
    catalog_dir = tmp_path / "project"
    catalog_dir.mkdir()
    rows = ["crop1,ph-1,Liver,Chemical,,a,data/crop1\n",
            "crop2,ph-2,Liver,Rapid HPF,,a,data/crop2\n",
            f"crop3,ph-2,Liver,Rapid HPF,,a,{BALL.format(r=96)}\n"]
    cfg = _project(catalog_dir, rows)
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    where = f"a relative source is taken from the catalog's folder, {catalog_dir}"
    assert (f"crop1: FAILED: {catalog_dir / 'data' / 'crop1'}: no such crop (the folder does not "
            f"exist); {where}") in err
    assert err.rstrip().endswith(
        f"  2 of them for one reason: no such crop (the folder does not exist); {where} "
        "(crop1, crop2)")
    assert ("2 failed in this build (reasons above: a source or a setting to put right, or a "
            "crop that can never be analysed") in err


def test_a_failure_reason_drops_only_the_parts_that_name_the_crop():
    from sitegen.build import CropOutcome, failure_reason, shared_failures

    def out(crop, message):
        return CropOutcome(crop, False, message)

    assert failure_reason(out("c1", "/d/c1: class 'cell': no dataset 's9'")) == \
        "class 'cell': no dataset 's9'"
    assert failure_reason(out("c1", "c1: /d/c1/cell: bad: zero voxels")) == "bad: zero voxels"
    # A part that does not name the crop stays, and so does a message that is only the crop.
    assert failure_reason(out("c1", "server said 503: try later (c1)")) == \
        "server said 503: try later (c1)"
    assert failure_reason(out("c1", "c1: ")) == "c1: "
    groups = shared_failures([out("a", "/x/a: gone"), out("b", "/x/b: gone"),
                              out("c", "/x/c: other"), out("d", "/y/d: other"),
                              out("e", "/z/e: gone"), out("f", "lonely")])
    assert groups == [("gone", ["a", "b", "e"]), ("other", ["c", "d"])]
    assert shared_failures([out("a", "one"), out("b", "two")]) == []


def test_a_second_build_on_a_busy_store_is_refused_and_leftovers_are_cleared(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    capsys.readouterr()
    # Another build holds the store (this process, standing in for it): refused at once.
    import os

    with store.exclusive("build"):
        assert _build(cfg, "--render-only") == 2
    err = capsys.readouterr().err
    assert (f"{store.root}: another sitegen build is writing this store (process {os.getpid()})"
            in err)
    # What a killed run leaves (a half-written table, a staging folder beside the site) is
    # removed by the next build, which holds the store.
    (store.root / ".tables.x.tmp").write_text("half")
    (tmp_path / ".site.tmp-dead").mkdir()
    assert _build(cfg, "--render-only") == 0
    assert "store: removed 1 temporary file(s) an interrupted run left" in capsys.readouterr().err
    assert not (store.root / ".tables.x.tmp").exists() and not (tmp_path / ".site.tmp-dead").exists()
    assert check(load_config(cfg)) == []


def test_workers_end_with_a_build_that_is_killed(tmp_path):
    """A kill -9 of the build left its worker processes computing, orphaned. On Linux they now
    die with it (PR_SET_PDEATHSIG), within moments."""
    import os
    import signal
    import subprocess
    import sys
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("the parent-death signal is Linux's")
    slow = "phantom:sphere?radius_nm={r}&margin_nm=64&voxel_nm=8"
    rows = [f"crop{i},ph-1,Liver,Chemical,,a,{slow.format(r=560 + 16 * i)}\n" for i in range(1, 5)]
    cfg = _project(tmp_path, rows)
    build = subprocess.Popen([sys.executable, "-m", "sitegen", "build", "--config", str(cfg),
                              "--workers", "2"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)

    def children(pid: int) -> list[int]:
        out = []
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                try:
                    with open(f"/proc/{entry}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                if int(fields[1]) == pid and fields[0] != "Z":
                    out.append(int(entry))
        return out

    try:
        deadline = time.monotonic() + 60
        while len(children(build.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        workers = children(build.pid)
        assert len(workers) >= 2, "the pool never started"
        time.sleep(1.0)  # the workers are inside a crop now
        os.kill(build.pid, signal.SIGKILL)
        build.wait(timeout=10)

        def alive(pid: int) -> bool:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    return f.read().rsplit(")", 1)[1].split()[0] != "Z"
            except OSError:
                return False

        deadline = time.monotonic() + 10
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(alive(p) for p in workers), "workers outlived the killed build"
    finally:
        if build.poll() is None:
            build.kill()
        for pid in locals().get("workers", []):  # never leave an orphan behind, pass or fail
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


@pytest.mark.parametrize("how", ["ctrl-c", "kill"])
def test_ctrl_c_stops_the_build_and_its_workers_with_one_line(tmp_path, how):
    """Ctrl-C sends SIGINT to the terminal's whole process group: the build and its workers. It
    used to end in some forty lines of KeyboardInterrupt traceback from every process. Now the
    build stops its workers itself and says so in one line, exit 130; the store stays whole, and
    the next build finishes the rest. A kill (SIGTERM to the build alone, as a job scheduler's
    time limit sends it) ended the build without a word; it now stops the same way, exit 143."""
    import os
    import signal
    import subprocess
    import sys
    import time

    slow = "phantom:sphere?radius_nm={r}&margin_nm=64&voxel_nm=8"
    rows = [f"crop{i},ph-1,Liver,Chemical,,a,{slow.format(r=560 + 16 * i)}\n" for i in range(1, 5)]
    cfg = _project(tmp_path, rows)
    # A process group of its own (as a shell gives a job), with SIGINT at its default.
    build = subprocess.Popen([sys.executable, "-m", "sitegen", "build", "--config", str(cfg),
                              "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        err_lines: list[str] = []
        while time.monotonic() < deadline:
            if os.path.exists(tmp_path / "cache"):
                break
            time.sleep(0.1)
        time.sleep(4.0)  # the pool is up and inside a crop
        if how == "ctrl-c":
            os.killpg(build.pid, signal.SIGINT)
        else:
            os.kill(build.pid, signal.SIGTERM)
        _, err = build.communicate(timeout=60)
        err_lines = err.strip().splitlines()
    finally:
        if build.poll() is None:
            os.killpg(build.pid, signal.SIGKILL)
    assert build.returncode == (130 if how == "ctrl-c" else 143), err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    said = "interrupted" if how == "ctrl-c" else "terminated (SIGTERM)"
    assert err_lines[-1].startswith(f"sitegen build: {said}; what was finished is kept"), err
    # Nothing of the group is left running.
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):
        os.killpg(build.pid, 0)
    assert _build(cfg) == 0
    assert sorted(Store(tmp_path / "results").read_per_crop()["crop"]) == [
        "crop1", "crop2", "crop3", "crop4"]


#: A build in a process of its own whose analysis, or whose paper, swallows a Ctrl-C as trimesh
#: does when one arrives while it imports an optional dependency (``except BaseException``
#: around the import, sitegen.stop): the signal is real, sent to the process itself.
_SWALLOWED_CTRL_C = """
import os, signal, sys, time
import sitegen.build, sitegen.render.paper
from sitegen.cli import main

def swallowing(real):
    def call(*args, **kwargs):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except BaseException:
            pass
        return real(*args, **kwargs)
    return call

if sys.argv[2] == "analysis":
    sitegen.build._analyze_job = swallowing(sitegen.build._analyze_job)
else:
    sitegen.render.paper.render_paper = swallowing(sitegen.render.paper.render_paper)
sys.exit(main(["build", "--config", sys.argv[1], "--workers", "1", *sys.argv[3:]]))
"""


@pytest.mark.parametrize("where", ["analysis", "paper"])
def test_a_ctrl_c_a_library_swallows_still_stops_the_build(tmp_path, where):
    """A Ctrl-C that arrived while trimesh imported networkx, about 3 s into a build, was
    caught by trimesh: the build ran to its end and exited 0 (11 of 15 Ctrl-Cs in that
    window, measured). Now a build stops at its next step, exit 130 and one line: the crop whose
    analysis swallowed it is not recorded (it may have failed on the wrapped import), and the
    next build analyses both crops. Swallowed while the paper is written, the last step, the
    build has finished, but its status still says that it was stopped."""
    import subprocess
    import sys

    rows = [f"crop{i},ph-1,Liver,{prep},,a,{PRESSED_BALL.format(r=r)}\n"
            for i, prep, r in ((1, "Chemical", 96), (2, "Rapid HPF", 128))]
    cfg = _project(tmp_path, rows)
    if where == "paper":
        assert _build(cfg) == 0
    run = subprocess.run([sys.executable, "-c", _SWALLOWED_CTRL_C, str(cfg), where]
                         + (["--render-only"] if where == "paper" else []),
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 130, run.stderr
    assert "Traceback" not in run.stderr, run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith(
        "sitegen build: interrupted; what was finished is kept"), run.stderr
    store = Store(tmp_path / "results")
    if where == "analysis":
        assert "crop1:" not in run.stderr and not store.has_per_crop(), run.stderr
        assert _build(cfg) == 0
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]


def test_a_crop_with_no_cell_of_the_suites_least_volume_is_a_warning(tmp_path, capsys):
    """[suite] min_cell_volume_nm3 above every cell's volume leaves the suite's per-cell
    measures n/a and the cell density 0: the build said nothing, and the tables showed it."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{PRESSED_BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    cfg.write_text(cfg.read_text() + "[suite]\nmin_cell_volume_nm3 = 1e20\n")
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    rows = Store(tmp_path / "results").read_suite("native_sa_v")
    total = int(rows["n_cells_total"].iloc[0])
    assert total >= 2 and int(rows["n_cells_passing"].iloc[0]) == 0
    assert (f"  crop1: warning: none of its {total} cells reaches the wider suite's [suite] "
            "min_cell_volume_nm3 = 1e+20 nm^3, so its per-cell measures (surface-to-volume, "
            "roughness, curvature shares) are n/a and its cell density 0") in err
    # At the default every cell of the phantom passes, and nothing is said; the suite alone
    # runs again (its Metric 8 results are fresh), and says it as a whole analysis does.
    cfg.write_text(cfg.read_text().replace("min_cell_volume_nm3 = 1e20", ""))
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "crop1: wider suite only" in err and "cells reaches the wider suite's" not in err
    cfg.write_text(cfg.read_text() + "min_cell_volume_nm3 = 1e20\n")
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "crop1: wider suite only" in err and "cells reaches the wider suite's" in err


def test_catalog_crops_without_results_are_named_not_dropped_silently(tmp_path, capsys):
    """A build of one crop into a new store publishes one crop of the catalog's two: the build
    warns, naming the other, and the Overview says that the site shows fewer than the catalog."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{PRESSED_BALL.format(r=96)}\n",
            f"crop2,ph-2,Liver,Rapid HPF,,b,{PRESSED_BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg, "--crop", "crop1") == 0
    err = capsys.readouterr().err
    assert ("warning: 1 of the catalog's 2 crops has no results in the store and is left out "
            "of the site and the paper: crop2; 1 was not analysed") in err
    index = " ".join((tmp_path / "site" / "index.html").read_text(encoding="utf-8").split())
    assert ("holds <span data-count-of=\"per_crop\">1</span> crop, of the catalog's 2: 1 catalog "
            "crop has no results in it and is not shown (crop2).") in index
    assert _build(cfg) == 0
    assert "warning:" not in capsys.readouterr().err
    index = " ".join((tmp_path / "site" / "index.html").read_text(encoding="utf-8").split())
    assert "holds <span data-count-of=\"per_crop\">2</span> crops." in index


def test_a_dataset_of_both_preparations_is_a_warning_naming_its_crops(tmp_path, capsys):
    """A dataset is one volume, prepared one way (catalog.mixed_preparation_datasets): a name
    shared by crops of both preparations is warned of, with the crops of each."""
    rows = [f"crop1,vol-a,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,vol-a,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n",
            f"crop3,vol-b,Liver,Rapid HPF,,b,{BALL.format(r=112)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert (f"warning: {tmp_path / 'crops.csv'}: dataset 'vol-a' holds crops of both "
            "preparations (Chemical: crop1; Rapid HPF: crop2); a dataset names one volume, "
            "prepared one way: give each volume a name of its own") in err
    assert "'vol-b'" not in err


def test_an_unfamiliar_tissue_is_a_warning_that_suggests_the_study_tissue(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Kidny,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert ("tissue 'Kidny' (1 crop(s): crop2) is not one of the study's tissues (Cortex, Heart, "
            "Kidney, Liver); it makes a group of its own; did you mean 'Kidney'?") in err
    assert "tissue 'Liver'" not in err


def test_imported_rows_set_aside_come_back_intact(tmp_path):
    """The shipped study store (imported rows, no manifest entries, imported suite rows) under
    a catalog of five of its crops, then under the whole catalog again: every file it had comes
    back with the same bytes, or, for the tables rewritten in another row order, the same
    values: the suite's imported rows included, which no analysis could make again."""
    import shutil

    from sitegen.recording import sync_with_catalog
    from sitegen.catalog import load_catalog

    root = tmp_path / "results"
    shutil.copytree(ROOT / "study" / "results", root)
    store = Store(root)
    def files():
        return {p.relative_to(root): p.read_bytes() for p in root.rglob("*")
                if p.is_file() and not p.name.startswith(".") and "set_aside" not in p.parts}

    original = files()
    full_csv = ROOT / "content" / "crops_study.csv"
    lines = full_csv.read_text().splitlines(keepends=True)
    (tmp_path / "five.csv").write_text("".join(lines[:6]))
    five = load_catalog(tmp_path / "five.csv")
    done = sync_with_catalog(store, five)
    assert len(store.read_per_crop()) == 5 and f"set aside {len(lines) - 6} crop(s)" in done[0]
    assert {len(store.read_suite(n)) for n in store.list_suite()} <= {5}
    sync_with_catalog(store, load_catalog(full_csv))
    assert store.set_aside.crops_held() == set()
    now = files()
    assert set(now) == set(original)
    shipped = Store(ROOT / "study" / "results")
    order = lambda table: table.sort_values("crop", ignore_index=True)  # noqa: E731
    for path, data in original.items():
        if path.name == "membrane_topology_per_crop.csv" or path.parts[0] == "suite":
            continue  # rewritten in another row order (and the suite's CRLF lines as LF)
        assert now[path] == data, path
    pd.testing.assert_frame_equal(order(store.read_per_crop()), order(shipped.read_per_crop()))
    assert store.list_suite() == shipped.list_suite()
    for name in shipped.list_suite():
        pd.testing.assert_frame_equal(order(store.read_suite(name)), order(shipped.read_suite(name)))


def _job_that_breaks_the_pool_then_hangs(args):
    # crop2 kills its process (the pool breaks, every crop runs again alone); crop1 and crop3
    # record each start in the marker folder and then take far longer than the test waits.
    import os
    import time

    crop = args[2].crop
    if crop == "crop2":
        os._exit(137)
    marker = os.environ["SITEGEN_TEST_MARKERS"]
    with open(os.path.join(marker, f"{crop}.{os.getpid()}"), "w"):
        pass
    time.sleep(120)
    return _ANALYZE_JOB(args)


def test_ctrl_c_while_a_crop_runs_again_alone_stops_its_process_at_once(tmp_path, monkeypatch,
                                                                      capsys):
    """After a worker died, the crops it took down run again one process each. A Ctrl-C then
    ends that process and the build at once, as it does in the pool, rather than waiting for
    the crop to finish (its worker ignores SIGINT: the build stops its workers itself)."""
    import os
    import signal
    import threading
    import time

    rows = [f"crop{i},ph-1,Liver,Chemical,,a,{BALL.format(r=80 + 16 * i)}\n" for i in range(1, 4)]
    cfg = _project(tmp_path, rows)
    markers = tmp_path / "markers"
    markers.mkdir()
    monkeypatch.setenv("SITEGEN_TEST_MARKERS", str(markers))
    monkeypatch.setattr(build_mod, "_analyze_job", _job_that_breaks_the_pool_then_hangs)

    def lone_worker() -> int | None:
        # A crop started in a second process: its lone re-run (the pool's start was the first).
        starts: dict[str, list[int]] = {}
        for path in markers.iterdir():
            crop, pid = path.name.split(".")
            starts.setdefault(crop, []).append(int(pid))
        again = [pids for pids in starts.values() if len(pids) >= 2]
        return max(again[0]) if again else None

    seen: dict[str, int] = {}

    def interrupt_when_a_crop_runs_alone():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            pid = lone_worker()
            if pid is not None:
                seen["pid"] = pid
                time.sleep(0.5)
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=interrupt_when_a_crop_runs_alone, daemon=True)
    start = time.monotonic()
    watcher.start()
    code = _build(cfg, "--workers", "2")
    elapsed = time.monotonic() - start
    watcher.join(timeout=5)
    assert "pid" in seen, "no crop ran again alone"
    assert code == 130
    assert "interrupted; what was finished is kept" in capsys.readouterr().err
    # Its crop would take 120 s: the build did not wait for it, and its process is gone.
    assert elapsed < 60
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(seen["pid"], 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail(f"the lone worker {seen['pid']} still runs")


@pytest.mark.parametrize("leaving", [True, False])
def test_an_interrupted_move_is_finished_by_the_next_build(tmp_path, monkeypatch, capsys, leaving):
    """Killed between a crop's row moving and its folder following (the widest window), in
    either direction: the next sync finishes the move, and the crop is whole in one place."""
    import sitegen.store as store_mod

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    from sitegen.catalog import load_catalog

    (tmp_path / "one.csv").write_text(HEADER + rows[1])
    narrow, full = load_catalog(tmp_path / "one.csv"), load_catalog(tmp_path / "crops.csv")
    if not leaving:
        recording.sync_with_catalog(store, narrow)
    settle = store_mod.settle_crops

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(store_mod, "settle_crops", killed)
    with pytest.raises(KeyboardInterrupt):
        recording.sync_with_catalog(store, narrow if leaving else full)
    monkeypatch.setattr(store_mod, "settle_crops", settle)
    owner, other = (store.set_aside, store) if leaving else (store, store.set_aside)
    assert "crop1" in owner.crops_with_rows() and "crop1" not in other.crops_with_rows()
    assert other.list_crops().count("crop1") == 1  # the folder is still behind
    recording.sync_with_catalog(store, narrow if leaving else full)
    assert "crop1" not in other.crops_held()
    assert owner.list_crops().count("crop1") == 1 and "crop1" in owner.read_manifest()["crops"]
    if not leaving:  # back in the catalog's store: fresh, not analysed again
        capsys.readouterr()
        assert _build(cfg) == 0
        assert "analysis: 0 stale crop(s), 2 fresh" in capsys.readouterr().err
        assert check(load_config(cfg)) == []


def test_cell_ids_beyond_a_floats_reach_are_published_exactly(tmp_path):
    """uint64 instance ids above 2^53 (a float's integers) are legal; the analysed cell's id is
    shown exactly on its page and highlighted in its Neuroglancer link (it once came out as the
    nearest float, ...904 for ...913, and the link highlighted nothing)."""
    import dataclasses
    import json
    import re
    import urllib.parse

    from sitegen import phantoms

    big = 2**62 + 9
    ph = phantoms.make("slabs", gap_nm=48.0, thickness_nm=96.0, width_nm=256.0, voxel_nm=16.0)
    cells = ph.cells.astype(np.uint64)
    cells[cells > 0] += big - 1
    path = phantoms.write_crop(dataclasses.replace(ph, cells=cells), tmp_path / "bucket",
                               dataset="ds", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ds,Liver,Chemical,,a,{path}\n"])
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    analysed = int(store.read_per_crop()["cell_id"].iloc[0])
    assert analysed in (big, big + 1)
    page = (tmp_path / "site" / "crops" / "crop1.html").read_text()
    assert str(analysed) in page and str(int(float(analysed))) not in page
    link = re.search(r'href="(https://[^"]*neuroglancer[^"]*)"', page) or re.search(
        r'href="([^"]*#!%7B[^"]*)"', page)
    state = json.loads(urllib.parse.unquote(link.group(1).split("#!", 1)[1]))
    cells_layer = next(layer for layer in state["layers"] if layer["name"] == "cells")
    assert list(cells_layer["segmentColors"]) == [str(analysed)]
    assert check(load_config(cfg)) == []


def _quoted(site, name):
    import re

    found = set(re.findall(rf'data-param="{re.escape(name)}" data-kind="[a-z_]+">([^<]*)<',
                           (site / "methods.html").read_text()))
    assert len(found) == 1, found
    return found.pop()


def test_a_render_only_build_quotes_the_parameters_its_numbers_were_computed_with(tmp_path,
                                                                                 capsys):
    """After an edit of sitegen.toml, a render-only build shows the store's numbers, so it
    quotes the parameters they were computed with, and warns; check names the stale
    parameter, of the analysis or of the suite; a full build brings all in line."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    site, numbers = tmp_path / "site", tmp_path / "paper" / "generated" / "numbers.tex"
    assert _quoted(site, "protrusion_sigma_nm") == "60"
    base = cfg.read_text()
    cfg.write_text(base + "[analysis]\nprotrusion_sigma_nm = 80.0\n")
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 0
    err = capsys.readouterr().err
    assert ("warning: the store's results were computed with [analysis] protrusion_sigma_nm = "
            "60.0 (the configuration: 80.0)") in err
    assert _quoted(site, "protrusion_sigma_nm") == "60"
    assert r"\newcommand{\ProtrusionSigmaNm}{60}" in numbers.read_text()
    assert any("analysis.protrusion_sigma_nm = 60.0" in line for line in check(load_config(cfg)))

    cfg.write_text(base + "[suite]\nmin_cell_volume_nm3 = 5000000.0\n")
    assert any("suite.min_cell_volume_nm3 = 2560000.0" in line
               for line in check(load_config(cfg)))
    # An entry written before the store recorded one of the suite's fields says so.
    store = Store(tmp_path / "results")
    manifest = store.read_manifest()
    del manifest["crops"]["crop1"]["suite"]["surface_sigma_vox"]
    store.write_manifest(manifest)
    problems = check(load_config(cfg))
    assert any("1 crop(s) were computed before the store recorded suite.surface_sigma_vox, "
               "which the catalog and configuration now give as 1.5 (crop1)" in line
               for line in problems)
    assert not any('"<absent>"' in line for line in problems), problems
    # And one that recorded a field this sitegen no longer has.
    manifest = store.read_manifest()
    manifest["crops"]["crop1"]["suite"]["retired_knob"] = 3
    store.write_manifest(manifest)
    problems = check(load_config(cfg))
    assert any("1 crop(s) were computed with suite.retired_knob = 3, which this sitegen no "
               "longer records (crop1)" in line for line in problems), problems
    assert not any('"<absent>"' in line for line in problems), problems
    # An entry that does not spell the suite's parameters out is judged by its fingerprint.
    manifest = store.read_manifest()
    del manifest["crops"]["crop1"]["suite"]
    store.write_manifest(manifest)
    assert any("fingerprint = " in line for line in check(load_config(cfg)))
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "warning: the store's" not in capsys.readouterr().err
    assert _quoted(site, "suite.min_cell_volume_nm3") == "5000000"
    assert check(load_config(cfg)) == []


def test_check_finds_the_site_stale_after_an_edit_of_a_page_a_template_or_a_setting(tmp_path):
    """The site is made from more than the store: an edited page, template, catalog or [site]
    setting makes it stale for check, as a changed store does, until it is rendered again."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    assert check(load_config(cfg)) == []
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    index = (ROOT / "content" / "pages" / "index.md").read_text()
    (pages / "index.md").write_text(index + "\nA sentence of our own.\n")
    assert any("pages/index.md changed" in line for line in check(load_config(cfg)))
    assert _build(cfg, "--render-only") == 0
    assert check(load_config(cfg)) == []
    assert "A sentence of our own." in (tmp_path / "site" / "index.html").read_text()

    base = cfg.read_text()
    cfg.write_text(base + '[site]\ntitle = "Our companion"\n')
    assert any("sitegen.toml [site] changed" in line for line in check(load_config(cfg)))
    # Methods quotes the parameters the store's numbers were computed with: after a [suite],
    # [analysis] or [data] edit that no build has applied, the store is what is behind the
    # configuration, and check names it (its key, and that a build mends it); the site, which
    # shows that store as it is, is not called stale besides.
    for section, line, key in (("suite", "flat_curvature_per_nm = 0.003", "suite.flat_curvature_per_nm"),
                               ("analysis", "protrusion_sigma_nm = 80.0", "analysis.protrusion_sigma_nm"),
                               ("data", "ecs_classes = [\"ecs\", \"bm\"]", "data.ecs_classes")):
        cfg.write_text(base + f"[{section}]\n{line}\n")
        problems = check(load_config(cfg))
        assert any(problem.startswith("manifest ") and f"computed with {key} = " in problem
                   and problem.endswith("rebuild them") for problem in problems), problems
        assert not [p for p in problems if p.startswith("site ")], problems
    cfg.write_text(base)
    assert check(load_config(cfg)) == []
    templates = tmp_path / "templates"
    templates.mkdir()
    base_html = (ROOT / "templates" / "base.html").read_text()
    (templates / "base.html").write_text(base_html.replace("</body>", "<!-- ours --></body>"))
    assert any("templates/base.html changed" in line for line in check(load_config(cfg)))


def test_a_crop_coarser_than_the_working_grid_is_named_and_marked(tmp_path):
    """SPEC: a crop coarser than 16 nm is analysed at its own size and flagged. The flag is
    visible: Methods gives the native voxel sizes of these crops and names the coarse one, and
    its gallery card (only its card) carries the mark."""
    import re

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=160).replace('voxel_nm=16', 'voxel_nm=32')}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128).replace('voxel_nm=16', 'voxel_nm=8')}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    flags = Store(tmp_path / "results").read_per_crop().set_index("crop")["coarse_flag"]
    assert bool(flags["crop1"]) and not bool(flags["crop2"])
    methods = re.sub(r"<[^>]+>", "", (tmp_path / "site" / "methods.html").read_text())
    methods = " ".join(methods.split())
    assert ("The crops come at native voxel sizes of 8 or 32 nm (the voxels of the "
            "segmentations, which can be finer than the EM's).") in methods
    assert "Here that is crop1 (32,32,32 nm): it is in the tables with the others" in methods
    gallery = (tmp_path / "site" / "gallery.html").read_text()
    cards = dict(re.findall(r'<article class="card" id="card-(crop\d)"(.*?)</article>', gallery,
                            flags=re.S))
    assert 'class="badge coarse"' in cards["crop1"] and "badge coarse" not in cards["crop2"]


def test_a_page_of_the_projects_own_is_rendered_and_in_the_navigation(tmp_path, capsys):
    """As in MkDocs, a Markdown page the project adds is a page of the site: rendered from the
    store through the same helpers, linked from every page's navigation, and checked."""
    import re

    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "lab-notes.md").write_text(
        "---\ntitle: Lab notes\nauthor: us\n---\n# Lab notes\n\nThe store holds "
        "{{ count('per_crop') }} crop, analysed at {{ param('working_voxel_nm', 'sigma') }} nm.\n",
        encoding="utf-8")
    capsys.readouterr()
    assert _build(cfg) == 0
    # The build tells the author of the key it ignores.
    assert (f"warning: {pages / 'lab-notes.md'}: front matter 'author' is not a key a page has"
            in capsys.readouterr().err)
    page = (tmp_path / "site" / "lab-notes.html").read_text()
    text = " ".join(re.sub(r"<[^>]+>", " ", page).split())
    assert "The store holds 1 crop, analysed at 16 nm." in text
    assert page.count("<h1") == 1  # its own heading, not the title's as well
    assert (tmp_path / "site" / "methods.html").read_text().count("<h1") == 1
    for name in ("index.html", "methods.html", "lab-notes.html"):
        nav = (tmp_path / "site" / name).read_text().split("<nav", 1)[1].split("</nav>", 1)[0]
        assert 'href="lab-notes.html"' in nav and ">Lab notes<" in nav
    assert check(load_config(cfg)) == []
    (pages / "lab-notes.md").write_text("# Changed\n", encoding="utf-8")
    assert any("pages/lab-notes.md changed" in line for line in check(load_config(cfg)))


def test_the_measured_figures_follow_their_three_inputs(tmp_path, monkeypatch, capsys):
    """The method's figures are kept with the parameters, the analysis code and the phantom
    generator they were measured with: a change of any one makes `measure` measure again and
    `check` name it, and nothing changed measures nothing. The measurement itself is stood in
    for (its numbers are tested in test_analysis_calibration); only the bookkeeping is tested.
    The store holds imported rows only, as the shipped study store does: its figures are
    checked all the same."""
    import shutil

    import sitegen.analysis.calibration as calibration
    import sitegen.phantoms.layout as layout

    calls = []
    monkeypatch.setattr(calibration, "measurement_figures",
                        lambda params: calls.append(params) or {"flat_aligned_vertices": 1})
    shutil.copytree(ROOT / "study" / "results", tmp_path / "results")
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(f'[paths]\ncatalog = "{ROOT / "content" / "crops_study.csv"}"\n'
                   'results = "results"\n')

    def measured_again() -> bool:
        before = len(calls)
        assert main(["measure", "--config", str(cfg)]) == 0
        return len(calls) > before

    def lines():
        return [x for x in check(load_config(cfg)) if "measurement figures" in x]

    assert not measured_again() and lines() == []  # measured with these parameters: current
    monkeypatch.setattr(freshness, "code_version", lambda: "0+analysis.other")
    assert any("computed by analysis code" in x for x in lines())
    assert measured_again() and not measured_again()
    monkeypatch.setattr(layout, "generator_hash", lambda: "f" * 12)
    assert any("on phantoms of generator" in x and "f" * 12 in x for x in lines())
    assert measured_again() and not measured_again()
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 50.0\n")
    assert any("computed with analysis.protrusion_sigma_nm = 60.0" in x for x in lines())
    assert measured_again() and lines() == []


class _StoodInMeasurements:
    """The shipped study store in ``tmp_path``, with both measurements stood in for (their
    numbers are tested in test_analysis_calibration and test_suite_calibration): Metric 8's
    returns one figure, the suite's every key at its flat cut; each call is counted, and the
    suite's Gaussian kept. ``measure()`` runs `sitegen measure` and says how many times each
    half was measured."""

    def __init__(self, tmp_path, monkeypatch):
        import shutil

        import sitegen.analysis.calibration as calibration
        import sitegen.analysis.suite_calibration as suite_calibration
        from sitegen.analysis.suite_calibration import SUITE_FIGURE_KEYS

        self.calls = {"metric8": 0, "suite": 0}
        self.sigmas: list[float] = []

        def metric8(params):
            self.calls["metric8"] += 1
            return {"flat_aligned_vertices": self.calls["metric8"]}

        def suite(params, sigma):
            self.calls["suite"] += 1
            self.sigmas.append(sigma)
            return dict.fromkeys(SUITE_FIGURE_KEYS, float(params.flat_curvature_per_nm))

        monkeypatch.setattr(calibration, "measurement_figures", metric8)
        monkeypatch.setattr(suite_calibration, "suite_figures", suite)
        shutil.copytree(ROOT / "study" / "results", tmp_path / "results")
        self.cfg = tmp_path / "sitegen.toml"
        self.base = (f'[paths]\ncatalog = "{ROOT / "content" / "crops_study.csv"}"\n'
                     'results = "results"\n')
        self.cfg.write_text(self.base)
        self.store = Store(tmp_path / "results")

    def measure(self) -> tuple[int, int]:
        before = dict(self.calls)
        assert main(["measure", "--config", str(self.cfg)]) == 0
        return (self.calls["metric8"] - before["metric8"],
                self.calls["suite"] - before["suite"])

    def figures(self) -> dict:
        return self.store.read_manifest()["store"]["measurements"]["figures"]

    def lines(self) -> list[str]:
        return [x for x in check(load_config(self.cfg)) if "measurement figures" in x]


def test_the_suites_figures_follow_their_own_inputs(tmp_path, monkeypatch):
    """The suite's figures are kept with the [suite] table (and the surface's Gaussian, an
    [analysis] key it shares) and the suite's code: a change of either measures them again and
    keeps Metric 8's, a change of an [analysis] key the suite does not use measures Metric 8's
    alone, and `check` names each. Both measurements are stood in for (their numbers are tested
    in test_analysis_calibration and test_suite_calibration)."""
    stood = _StoodInMeasurements(tmp_path, monkeypatch)
    cfg, base, store = stood.cfg, stood.base, stood.store
    measure, figures, lines = stood.measure, stood.figures, stood.lines

    assert measure() == (0, 0) and lines() == []   # the shipped store is current
    cfg.write_text(base + "[suite]\nflat_curvature_per_nm = 0.001\n")
    # check's advice names this configuration, which is not ./sitegen.toml (by its path from the
    # working folder where it lies below it).
    shown = cfg.resolve()
    with contextlib.suppress(ValueError):
        shown = shown.relative_to(Path.cwd().resolve()).as_posix()
    assert lines() == [f"manifest {store.manifest_path}: the suite's measurement figures were "
                       "computed with suite.flat_curvature_per_nm = 0.002, the configuration "
                       f"now gives 0.001; run `sitegen measure --config {shown}`"]
    shipped = figures()["flat_tilted_abs_curvature_p50_nm-1"]
    assert measure() == (0, 1) and measure() == (0, 0) and lines() == []
    assert figures()["suite_tilted_fraction_flat"] == 0.001
    assert figures()["flat_tilted_abs_curvature_p50_nm-1"] == shipped   # Metric 8's kept
    cfg.write_text(base + "[suite]\nflat_curvature_per_nm = 0.001\n"
                   "[analysis]\nprotrusion_sigma_nm = 50.0\n")
    assert measure() == (1, 0)
    assert figures()["suite_tilted_fraction_flat"] == 0.001             # the suite's kept
    assert "flat_tilted_abs_curvature_p50_nm-1" not in figures()       # the stand-in's own
    # The surface's Gaussian is both halves' input, and named once, as an [analysis] key.
    cfg.write_text(base + "[suite]\nflat_curvature_per_nm = 0.001\n"
                   "[analysis]\nprotrusion_sigma_nm = 50.0\nsurface_sigma_vox = 2.0\n")
    assert [x.split(": ", 1)[1] for x in lines()] == [
        "the measurement figures were computed with analysis.surface_sigma_vox = 1.5, "
        f"the configuration now gives 2.0; run `sitegen measure --config {shown}`"]
    assert measure() == (1, 1) and lines() == []
    monkeypatch.setattr(freshness, "suite_code_version", lambda: "0+suite.other")
    assert any("the suite's measurement figures were computed by suite code" in x
               and "0+suite.other" in x for x in lines())
    assert measure() == (0, 1) and lines() == []
    # A store measured before it kept the suite's figures is told to measure them.
    manifest = store.read_manifest()["store"]["measurements"]
    store.update_manifest(key="measurements", entry={
        k: v for k, v in manifest.items() if k not in ("suite", "suite_code_version")})
    assert lines() == [f"manifest {store.manifest_path}: the suite's measurement figures are "
                       "missing or record no parameters (measured before the store kept them); "
                       f"run `sitegen measure --config {cfg}`"]
    assert measure() == (0, 1) and lines() == []


def test_a_projects_own_page_with_a_broken_front_matter_is_its_own_error(tmp_path, capsys):
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "notes.md").write_text("---\ntitle: Notes\nNo closing line.\n", encoding="utf-8")
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    assert f"{pages / 'notes.md'}:1: front matter opened by '---' is never closed" in err


def test_each_half_of_a_crop_runs_again_only_when_its_own_inputs_change(tmp_path, capsys,
                                                                        monkeypatch):
    """Metric 8 and the wider suite have fingerprints of their own: a [suite] edit runs the suite
    alone (Metric 8's files are not touched), an [analysis] key the suite does not use runs
    Metric 8 alone (the suite's rows are kept), and the surface's Gaussian, which both use, runs
    both. Each partial run leaves the store as a whole build with the same configuration does."""
    import json

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")

    def state():
        manifest = store.read_manifest()["crops"]
        return ({c: store.crop_file(c, "mesh.npz").stat().st_mtime_ns for c in ("crop1", "crop2")},
                {c: store.read_crop_suite(c) for c in ("crop1", "crop2")},
                store.read_per_crop().set_index("crop"),
                {c: (e["fingerprint"], e["suite_fingerprint"]) for c, e in manifest.items()})

    mesh0, suite0, rows0, fp0 = state()
    base = cfg.read_text()

    # [suite]: check names the key; the build runs the suite alone.
    cfg.write_text(base + "[suite]\nnarrow_width_nm = 50.0\n")
    assert any("suite.narrow_width_nm = 200.0" in x and "now give 50.0" in x
               for x in check(load_config(cfg)))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "2 stale crop(s), 0 fresh; 2 for the wider suite alone" in err
    # The log says why, by the key of sitegen.toml, and nothing else is given as a reason.
    assert "\n  suite.narrow_width_nm 200.0 -> 50.0: 2 crop(s) (crop1, crop2)\n" in err
    assert "analysis." not in err and "code changed" not in err
    mesh1, suite1, rows1, fp1 = state()
    assert mesh1 == mesh0
    pd.testing.assert_frame_equal(rows1, rows0)
    for crop in ("crop1", "crop2"):
        assert fp1[crop][0] == fp0[crop][0] and fp1[crop][1] != fp0[crop][1]
        # Fewer ECS voxels are narrow under 50 nm than under 200 nm.
        assert (suite1[crop]["native_ecs_width"]["narrow_fraction"]
                < suite0[crop]["native_ecs_width"]["narrow_fraction"])
    assert check(load_config(cfg)) == []
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 0 stale crop(s), 2 fresh" in capsys.readouterr().err

    # [analysis] protrusion_sigma_nm (Metric 8 only): the suite's rows and record stay.
    cfg.write_text(base + "[suite]\nnarrow_width_nm = 50.0\n"
                   "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "2 stale crop(s), 0 fresh; 2 for Metric 8 alone" in err
    assert "\n  analysis.protrusion_sigma_nm 60.0 -> 40.0: 2 crop(s) (crop1, crop2)\n" in err
    # Each crop's line says which part ran, as a suite-only crop's does.
    assert all(re.search(rf"\n  {c}: cell \d+, .*; Metric 8 alone, its wider-suite rows are "
                         r"fresh \(", err) for c in ("crop1", "crop2")), err
    mesh2, suite2, rows2, fp2 = state()
    assert suite2 == suite1
    assert all(mesh2[c] != mesh1[c] for c in mesh2)
    assert (rows2["abs_deviation_p50_nm"] != rows1["abs_deviation_p50_nm"]).all()
    assert all(fp2[c][0] != fp1[c][0] and fp2[c][1] == fp1[c][1] for c in fp2)
    assert check(load_config(cfg)) == []

    # The same configuration built whole, in a fresh project: the same rows and suite rows.
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    fresh_cfg = _project(fresh, rows)
    fresh_cfg.write_text(cfg.read_text())
    assert _build(fresh_cfg) == 0
    whole = Store(fresh / "results")
    assert {c: whole.read_crop_suite(c) for c in ("crop1", "crop2")} == suite2
    pd.testing.assert_frame_equal(whole.read_per_crop().set_index("crop"), rows2)
    assert json.dumps({c: e["suite_fingerprint"] for c, e in
                       whole.read_manifest()["crops"].items()}, sort_keys=True) == \
        json.dumps({c: fp2[c][1] for c in fp2}, sort_keys=True)

    # The surface's Gaussian is an input of both: the crops run whole.
    cfg.write_text(cfg.read_text() + "surface_sigma_vox = 1.25\n")
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "analysis: 2 stale crop(s), 0 fresh\n" in err and "alone" not in err
    # One key of sitegen.toml, named once (the suite's record holds it too).
    assert err.count("surface_sigma_vox") == 1
    assert "\n  analysis.surface_sigma_vox 1.5 -> 1.25: 2 crop(s) (crop1, crop2)\n" in err
    assert check(load_config(cfg)) == []

    # Code only the suite runs: check names it, and the build runs the suite alone.
    monkeypatch.setattr(freshness, "suite_code_version", lambda: "0+suite.changed")
    assert any("2 crop(s) were computed with suite_code_version = " in x and "0+suite.changed" in x
               for x in check(load_config(cfg)))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "2 for the wider suite alone" in err
    assert "\n  the suite's code changed: 2 crop(s) (crop1, crop2)\n" in err
    assert check(load_config(cfg)) == []


def test_metric8_runs_none_of_the_modules_its_code_version_leaves_out():
    """code_version() leaves the suite-only modules out of Metric 8's hash; that is right only if
    a crop's Metric 8 analysis never runs them. Checked in a fresh interpreter."""
    import ast
    import subprocess
    import sys

    script = (
        "import sys, numpy as np\n"
        "from sitegen.analysis import analyze_crop\n"
        "z, y, x = np.ogrid[:40, :40, :40]\n"
        "cells = (((z - 20) ** 2 + (y - 20) ** 2 + (x - 20) ** 2) < 12 ** 2).astype('u4')\n"
        "analyze_crop(cells, cells == 0, (16.0, 16.0, 16.0))\n"
        "print(sorted(m for m in sys.modules if m.startswith('sitegen.analysis.')))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout
    loaded = {m.rsplit(".", 1)[1] + ".py" for m in ast.literal_eval(out)}
    assert "pipeline.py" in loaded and "curvature.py" in loaded
    assert not loaded & set(freshness.SUITE_ONLY_MODULES)
    sources = freshness._analysis_sources(suite=False)
    assert "analysis/pipeline.py" in sources and "io.py" in sources
    assert not {f"analysis/{m}" for m in freshness.SUITE_ONLY_MODULES} & set(sources)


def test_a_failed_suite_only_run_keeps_metric8_and_publishes_no_stale_suite_rows(
        tmp_path, capsys, monkeypatch):
    """A [suite] edit whose suite run fails: the crops' Metric 8 results are fresh and stay (the
    same files, the same rows), their suite rows of the old parameters are not published (the
    store's suite/ tables drop them), check says they are stale, and once the suite runs again
    it is run alone."""
    import sitegen.analysis.suite as suite_mod
    from sitegen.errors import AnalysisError

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    mesh = {c: store.crop_file(c, "mesh.npz").stat().st_mtime_ns for c in ("crop1", "crop2")}
    before = store.read_per_crop().set_index("crop")
    assert set(store.read_suite("native_ecs_width")["crop"]) == {"crop1", "crop2"}

    cfg.write_text(cfg.read_text() + "[suite]\nnarrow_width_nm = 50.0\n")
    real = suite_mod.suite_rows

    def failing(*args, **kwargs):
        raise AnalysisError("the suite failed here")

    monkeypatch.setattr(suite_mod, "suite_rows", failing)
    capsys.readouterr()
    assert _build(cfg) != 0
    err = capsys.readouterr().err
    assert "2 for the wider suite alone" in err and "keeps its Metric 8 results" in err
    pd.testing.assert_frame_equal(store.read_per_crop().set_index("crop"), before)
    assert {c: store.crop_file(c, "mesh.npz").stat().st_mtime_ns for c in mesh} == mesh
    assert all(store.read_crop_suite(c) == {} for c in mesh)
    assert all("suite_fingerprint" not in e for e in store.read_manifest()["crops"].values())
    table = store.read_suite("native_ecs_width")
    assert table is None or table.empty or not set(table["crop"]) & set(mesh)
    assert any("suite.narrow_width_nm" in x for x in check(load_config(cfg)))

    monkeypatch.setattr(suite_mod, "suite_rows", real)
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "2 for the wider suite alone" in capsys.readouterr().err
    assert set(store.read_suite("native_ecs_width")["crop"]) == {"crop1", "crop2"}
    assert check(load_config(cfg)) == []


def test_the_suite_code_version_hashes_every_analysis_module_and_check_names_a_missing_one(
        tmp_path):
    """The suite runs Metric 8's own steps, so its code version hashes the whole analysis
    package and the reader; and an entry without a suite fingerprint (a store of an older
    sitegen) is named by check, not passed."""
    package = ROOT / "sitegen" / "analysis"
    assert set(freshness._analysis_sources(suite=True)) == {
        f"analysis/{p.name}" for p in package.glob("*.py")} | {"io.py"}
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    manifest = store.read_manifest()
    manifest["crops"]["crop1"].pop("suite_fingerprint")
    store.write_manifest(manifest)
    assert any("suite_fingerprint" in x and "crop1" in x for x in check(load_config(cfg)))


def _packed():
    return phantoms.make("packed_cells", n_cells=6, size_nm=640.0, gap_nm=48.0, voxel_nm=16.0,
                         seed=2)


def _bad_ecs_beside_a_good_crop(tmp_path, ph, ecs):
    """A project of two crops of one phantom: crop1 with the ECS mask ``ecs``, crop2 as made."""
    bad = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop1",
                              classes={"cell": ph.cells, "ecs": ecs}, levels=1)
    good = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop2", levels=1)
    return _project(tmp_path, [f"crop1,ds,Liver,Chemical,,a,{bad}\n",
                               f"crop2,ds,Liver,Rapid HPF,,a,{good}\n"]), bad


def test_a_crop_whose_ecs_covers_its_cells_is_named_in_the_log(tmp_path, capsys):
    """Voxels labelled both cell and ECS are kept as annotated; beyond 1 % of the cell voxels
    the build says so, with the count and the share, while the crop is still analysed. A crop
    without such voxels gets no warning."""
    ph = _packed()
    covered = ph.ecs | (ph.cells == ph.cells[20, 20, 20])      # one whole cell also marked ECS
    cfg, _ = _bad_ecs_beside_a_good_crop(tmp_path, ph, covered)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    n = int(np.count_nonzero(covered & (ph.cells != 0)))
    share = n / np.count_nonzero(ph.cells)
    assert 0.01 < share < 0.5
    assert (f"crop1: warning: {n} voxels ({share:.1%} of the cell voxels) are labelled both as "
            "a cell and as ECS (ecs_cell_overlap_voxels)") in err
    assert "crop2: warning" not in err


def test_a_crop_whose_ecs_covers_most_of_its_cells_fails_and_the_others_go_on(tmp_path, capsys):
    """An ECS mask over more than half of the cell voxels (here an inverted one: every voxel
    that is not ECS marked ECS, so every cell voxel) cannot say where a membrane is: the crop
    fails with the count and the share, before any analysis, and the crop beside it is
    analysed and published."""
    ph = _packed()
    inverted = ~ph.ecs
    cfg, bad = _bad_ecs_beside_a_good_crop(tmp_path, ph, inverted)
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    cells = int(np.count_nonzero(ph.cells))
    n = int(np.count_nonzero(inverted & (ph.cells != 0)))
    assert n == cells
    assert (f"crop1: FAILED: {bad}: the ECS ('ecs') covers {n} of the {cells} voxels labelled as a "
            "cell (100%): with more than 50% of the cells also ECS the masks cannot say where a "
            "membrane is (an inverted ECS mask, or the wrong class?)") in err
    assert list(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop2"]


def test_a_local_crop_edited_in_place_is_analysed_again_and_a_copy_is_not(tmp_path, capsys):
    """A local crop is compared by its files: an edit of its labels under the same path makes it
    stale (and `check` says so before the rebuild); the same bytes with new modification times
    (a copy that did not keep them) and a class the build does not read leave it fresh."""
    import os

    import zarr

    from sitegen.phantoms.layout import materialize

    group = materialize(BALL.format(r=128), tmp_path / "mirror", dataset="ph-1", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{group}\n"])
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    record = store.read_manifest()["crops"]["crop1"]["data"]
    mesh = store.crop_file("crop1", "mesh.npz").stat()
    rows_before = store.read_per_crop()

    def fresh():
        capsys.readouterr()
        assert _build(cfg) == 0
        err = capsys.readouterr().err
        return "analysis: 0 stale crop(s), 1 fresh" in err, err

    # New modification times, same bytes: fresh, not analysed again, the stamp is renewed.
    for path in sorted((group / "cell").rglob("*")):
        if path.is_file():
            os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    assert fresh()[0]
    renewed = store.read_manifest()["crops"]["crop1"]["data"]
    assert renewed["digest"] == record["digest"] and renewed["stamp"] != record["stamp"]
    again = store.crop_file("crop1", "mesh.npz").stat()
    assert (again.st_ino, again.st_mtime_ns) == (mesh.st_ino, mesh.st_mtime_ns)

    # A class the build does not read: fresh.
    (group / "mito" / "s0").mkdir(parents=True)
    (group / "mito" / "s0" / "0.0.0").write_bytes(b"\x01" * 64)
    assert fresh()[0]
    assert check(load_config(cfg)) == []

    # The cell's labels edited in place: half the ball becomes a second cell. check names the
    # crop; the build analyses it again and its numbers change.
    cell = zarr.open_array(str(group / "cell" / "s0"), mode="r+")
    labels = cell[:]
    top = labels[: labels.shape[0] // 2]
    top[top > 0] = labels.max() + 1
    cell[:] = labels
    problems = check(load_config(cfg))
    assert any("the data of 1 crop(s) changed in place" in p and "crop1" in p for p in problems)
    ok, err = fresh()
    assert not ok and "the data of 1 crop(s) changed in place since they were analysed: crop1" in err
    # That is its one reason: it is not also listed under another.
    assert not [line for line in err.splitlines() if line.startswith("  ") and "crop(s) (" in line]
    after = store.read_per_crop()
    assert after.loc[0, "patch_faces"] < rows_before.loc[0, "patch_faces"]
    assert store.read_manifest()["crops"]["crop1"]["data"]["digest"] != record["digest"]
    assert check(load_config(cfg)) == []
    assert fresh()[0]

    # An entry written before sitegen kept the record: the data as they are now are adopted.
    manifest = store.read_manifest()
    del manifest["crops"]["crop1"]["data"]
    store.write_manifest(manifest)
    ok, err = fresh()
    assert ok and "1 crop(s) were analysed before sitegen recorded their data" in err
    assert "data" in store.read_manifest()["crops"]["crop1"]
    assert check(load_config(cfg)) == []


def test_a_local_crop_out_of_sight_keeps_its_results_and_the_log_says_why(tmp_path, capsys,
                                                                          monkeypatch):
    """A local crop whose folder is gone, or holds no zarr group, is not where the catalog says:
    its results are kept (as before sitegen compared data), and the log names it. A record that
    is no record (a hand-merged manifest's null) is replaced by one, not a crash; a crop whose
    files cannot be looked at is read again, and the log says so, not that it changed."""
    import shutil

    from sitegen.phantoms.layout import materialize

    group = materialize(BALL.format(r=128), tmp_path / "mirror", dataset="ph-1", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{group}\n"])
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    rows = store.read_per_crop()

    def build_log():
        capsys.readouterr()
        assert _build(cfg) == 0
        return capsys.readouterr().err

    shutil.move(str(group), str(tmp_path / "away"))
    group.mkdir()
    err = build_log()
    assert ("1 crop(s) are not where the catalog says; their results are kept, unverified: "
            "crop1 (its folder holds no zarr group)") in err
    assert "analysis: 0 stale crop(s), 1 fresh" in err
    pd.testing.assert_frame_equal(store.read_per_crop(), rows)
    assert check(load_config(cfg)) == []
    group.rmdir()
    assert ("1 crop(s) are not where the catalog says; their results are kept, unverified: "
            "crop1 (its folder does not exist)") in build_log()
    shutil.move(str(tmp_path / "away"), str(group))

    manifest = store.read_manifest()
    manifest["crops"]["crop1"]["data"] = None
    store.write_manifest(manifest)
    assert "were analysed before sitegen recorded their data" in build_log()
    assert isinstance(store.read_manifest()["crops"]["crop1"]["data"], dict)

    def unreadable(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(freshness, "data_changed", unreadable)
    err = build_log()
    assert "1 crop(s) have files that cannot be looked at, and are read again: crop1" in err
    assert "changed in place" not in err and "1 stale crop(s)" in err


def test_the_data_record_covers_the_ecs_is_taken_before_the_read_and_never_stops_a_build(
        tmp_path, capsys, monkeypatch):
    """The record is of every class the build reads (an ECS chunk's edit is a change too); it is
    taken before the crop is read, so that an edit made while the crop is read is found by the
    next build; a record that cannot be taken leaves the crop to the read, which succeeds; a
    crop whose files cannot be looked at is named by `check` too; a remote crop is never
    called out of sight."""
    from sitegen.catalog import load_catalog
    from sitegen.phantoms.layout import materialize

    group = materialize(BALL.format(r=128), tmp_path / "mirror", dataset="ph-1", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{group}\n"])
    config = load_config(cfg)
    assert freshness.data_classes(config) == ["cell", "ecs"]

    # A record that cannot be taken: the build goes on, the crop is analysed, no record kept.
    real_record = build_mod.data_record
    monkeypatch.setattr(build_mod, "data_record", lambda *a, **k: (_ for _ in ()).throw(
        PermissionError(13, "Permission denied")))
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    assert "data" not in store.read_manifest()["crops"]["crop1"]
    monkeypatch.setattr(build_mod, "data_record", real_record)

    # An edit made while the crop is read (after the record was taken).
    real_read = build_mod.read_crop
    chunk = next(p for p in sorted((group / "ecs" / "s0").rglob("*")) if p.is_file()
                 and not p.name.startswith("."))

    def read_then_edit(*args):
        crop = real_read(*args)
        chunk.write_bytes(chunk.read_bytes() + b"")  # same bytes, new time: no change
        return crop

    monkeypatch.setattr(build_mod, "read_crop", read_then_edit)
    assert _build(cfg, "--force") == 0
    monkeypatch.setattr(build_mod, "read_crop", real_read)
    capsys.readouterr()
    assert _build(cfg) == 0
    assert "analysis: 0 stale crop(s), 1 fresh" in capsys.readouterr().err

    def read_then_change(*args):
        crop = real_read(*args)
        chunk.write_bytes(chunk.read_bytes()[::-1])
        return crop

    monkeypatch.setattr(build_mod, "read_crop", read_then_change)
    assert _build(cfg, "--force") == 0
    monkeypatch.setattr(build_mod, "read_crop", real_read)
    # The ECS chunk changed after the record: the next look finds it.
    catalog = load_catalog(config.path("catalog"))
    recorded = store.read_manifest()["crops"]["crop1"]
    assert freshness.crop_data_changed(config, catalog, catalog.entries[0], recorded).status == \
        freshness.DATA_CHANGED
    assert any("changed in place" in line for line in check(config))

    # Files that cannot be looked at: check names the crop as well.
    monkeypatch.setattr(freshness, "data_changed", lambda *a: (_ for _ in ()).throw(
        PermissionError(13, "Permission denied")))
    assert any("cannot be looked at" in line and "crop1" in line for line in check(config))


def test_a_remote_crop_re_exported_is_analysed_again_and_one_out_of_reach_is_kept(
        tmp_path, http_server, capsys):
    """A crop read over HTTP is compared by its metadata documents: fresh while they stay as
    they were; re-exported with an edit (its voxel counts move), the build analyses it again
    (`check`, which stays offline, does not look); with the server down, the build keeps its
    results, unverified, says so, and still renders."""
    import shutil

    from sitegen.phantoms import make, write_crop

    folder, server = http_server
    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    path = write_crop(ball, folder, dataset="ph-1", crop="crop1")
    url = f"{server.base}/{path.relative_to(folder).as_posix()}"
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{url}\n"])
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    assert set(store.read_manifest()["crops"]["crop1"]["data"]) == {"metadata"}
    faces_before = store.read_per_crop().loc[0, "patch_faces"]

    def log():
        capsys.readouterr()
        assert _build(cfg) == 0
        return capsys.readouterr().err

    assert "analysis: 0 stale crop(s), 1 fresh" in log()
    assert check(load_config(cfg)) == []

    # An entry written before sitegen kept the record: the documents as they are are adopted.
    record = store.read_manifest()["crops"]["crop1"]["data"]
    manifest = store.read_manifest()
    del manifest["crops"]["crop1"]["data"]
    store.write_manifest(manifest)
    err = log()
    assert "analysis: 0 stale crop(s), 1 fresh" in err
    assert "1 crop(s) were analysed before sitegen recorded their data" in err
    assert store.read_manifest()["crops"]["crop1"]["data"] == record

    # Re-exported: the ECS of the crop's upper half is annotated as cell-free background.
    ecs = ball.ecs.copy()
    ecs[: ecs.shape[0] // 2] = False
    shutil.rmtree(path)
    write_crop(ball, folder, dataset="ph-1", crop="crop1",
               classes={"cell": ball.cells, "ecs": ecs.astype("uint8")})
    # check stays offline: the build is the one to look.
    assert check(load_config(cfg)) == []
    err = log()
    assert "the data of 1 crop(s) changed in place since they were analysed: crop1" in err
    assert store.read_per_crop().loc[0, "patch_faces"] < faces_before
    assert "analysis: 0 stale crop(s), 1 fresh" in log()

    # The bucket out of reach: the results are kept, the site is rendered, check is content.
    server.stop()
    err = log()
    assert ("the metadata of 1 remote crop(s) could not be fetched to compare with what was "
            "analysed; their results are kept, unverified: crop1 (") in err
    # ... with the reason: the error, which names the server it could not reach.
    reason = err.split("unverified: crop1 (", 1)[1].split("\n", 1)[0]
    assert server.base.removeprefix("http://") in reason, reason
    assert "analysis: 0 stale crop(s), 1 fresh" in err
    assert check(load_config(cfg)) == []


def test_remote_crops_refused_alike_are_named_once_with_their_reason(
        tmp_path, http_server, capsys, monkeypatch):
    """Two remote crops whose server answers 500: one group, "crop1, crop2 (...: HTTP 500 ...)"
    (the error's own text names each document's URL, so each crop was a group of its own)."""
    import conftest
    from sitegen.phantoms import make, write_crop

    folder, server = http_server
    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    rows = []
    for crop in ("crop1", "crop2"):
        path = write_crop(ball, folder, dataset="ph-1", crop=crop)
        rows.append(f"{crop},ph-1,Liver,Chemical,,a,{server.base}/{path.relative_to(folder).as_posix()}\n")
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    monkeypatch.setattr(conftest._QuietHandler, "do_GET", lambda self: self.send_error(500))
    capsys.readouterr()
    assert _build(cfg) == 0
    line = next(x for x in capsys.readouterr().err.splitlines() if "could not be fetched" in x)
    assert line.endswith("unverified: crop1, crop2 (ClientResponseError: HTTP 500 "
                         "Internal Server Error)"), line


def test_unreached_remote_crops_are_counted_and_grouped_by_reason(tmp_path, http_server,
                                                                 capsys, monkeypatch):
    """Three remote crops, two refused the same way and one timed out: all three are counted,
    each once, in groups by reason, each reason with its error's type: 'crop1, crop2
    (ConnectionRefusedError: ...); crop3 (TimeoutError: ...)'."""
    from sitegen.phantoms import make, write_crop

    folder, server = http_server
    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    rows = []
    for crop in ("crop1", "crop2", "crop3"):
        path = write_crop(ball, folder, dataset="ph-1", crop=crop)
        rows.append(f"{crop},ph-1,Liver,Chemical,,a,{server.base}/{path.relative_to(folder).as_posix()}\n")
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0

    def unreachable(url, *args, **kwargs):
        if "crop3" in url:
            raise TimeoutError("the server took too long")
        raise ConnectionRefusedError("[Errno 111] Connection refused")

    monkeypatch.setattr(freshness, "metadata_record", unreachable)
    capsys.readouterr()
    assert _build(cfg) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert ("the metadata of 3 remote crop(s) could not be fetched to compare with what was "
            "analysed; their results are kept, unverified: crop1, crop2 (ConnectionRefusedError: "
            "[Errno 111] Connection refused); crop3 (TimeoutError: the server took too long)") in err


def test_a_remote_crop_gone_from_its_address_keeps_its_results_unverified(tmp_path, http_server,
                                                                          capsys):
    """Every document of a remote crop answered 404 (a bucket path moved, a proxy that lost its
    way): as a local crop not where the catalog says, its results are kept, unverified, and the
    log says so; it used to read as a change of its data, then a failed read that removed
    them."""
    import shutil

    from sitegen.phantoms import make, write_crop

    folder, server = http_server
    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    path = write_crop(ball, folder, dataset="ph-1", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{server.base}/"
                              f"{path.relative_to(folder).as_posix()}\n"])
    assert _build(cfg) == 0
    rows = Store(tmp_path / "results").read_per_crop()
    shutil.move(str(path), str(tmp_path / "moved"))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = " ".join(capsys.readouterr().err.split())
    assert ("analysis: 1 crop(s) are not where the catalog says; their results are kept, "
            "unverified: crop1 (the server answers 404 Not Found for each of its metadata "
            "documents)") in err
    assert "changed in place" not in err and "could not be fetched" not in err
    assert "analysis: 0 stale crop(s), 1 fresh" in err
    pd.testing.assert_frame_equal(Store(tmp_path / "results").read_per_crop(), rows)


def test_the_log_says_why_each_crop_runs_again(tmp_path, capsys, monkeypatch):
    """One reason line per cause, with the crops it applies to: a crop never analysed, a crop
    whose source changed, changed analysis code, and --force, which gives no other reason for
    crops that were fresh. One crop in no region group is "1 crop", not "1 crops"."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,g,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "\n  not analysed before: 2 crop(s) (crop1, crop2)\n" in err
    assert "(1 crop in no region group)" in err

    # A third crop, and crop1 from another recipe.
    (tmp_path / "crops.csv").write_text(HEADER + rows[0].replace("r=96", "r=80").replace(
        "radius_nm=96", "radius_nm=80") + rows[1]
        + f"crop3,ph-1,Liver,Chemical,g,c,{BALL.format(r=112)}\n")
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "analysis: 2 stale crop(s), 1 fresh" in err
    reasons = [line for line in err.splitlines() if line.startswith("  ") and ": " in line
               and "crop(s) (" in line]
    assert reasons == ["  its source changed: 1 crop(s) (crop1)",
                       "  not analysed before: 1 crop(s) (crop3)"]

    monkeypatch.setattr(freshness, "code_version", lambda: "0+analysis.changed")
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "\n  the analysis code changed: 3 crop(s) (crop1, crop2, crop3)\n" in err

    assert _build(cfg, "--force") == 0
    err = capsys.readouterr().err
    assert "analysis: 3 stale crop(s), 0 fresh" in err
    assert "\n  --force: every asked-for crop is analysed again\n" in err
    assert not [line for line in err.splitlines() if "crop(s) (" in line and line.startswith("  ")]

    # A changed phantom generator is named as such.
    from sitegen.freshness import source_identity, suite_code_version

    config = load_config(cfg)
    entry = config.load_catalog().entries[0]
    recorded = {"fingerprint": "x", "source": {**source_identity(entry, config),
                                               "generator": "0" * 12}}
    assert freshness.stale_reasons(config, entry, recorded, (freshness.code_version(),
                                                             suite_code_version())) == [
        "the phantom generator changed", "the analysis code changed"]
    # A phantom replaced by real data (a new project's first step) only changed its source.
    import dataclasses

    now_data = dataclasses.replace(entry, source=str(tmp_path / "data" / "crop1"))
    recorded = {"fingerprint": "x", "source": source_identity(entry, config)}
    assert "generator" in recorded["source"]
    assert freshness.stale_reasons(config, now_data, recorded, (freshness.code_version(),
                                                                suite_code_version())) == [
        "its source changed", "the analysis code changed"]
    assert freshness.stale_reasons(config, entry, {**recorded, "source": source_identity(
        now_data, config)}, (freshness.code_version(), suite_code_version())) == [
        "its source changed", "the analysis code changed"]
    # A remote crop whose server moved (another port, host or scheme; the same path) says
    # from where to where: a user moving a local server saw only "its source changed".
    versions = (freshness.code_version(), suite_code_version())
    path = "/ds/ds.zarr/recon-1/labels/groundtruth/crop1"
    for was, now, said in (
            ("http://127.0.0.1:8765", "http://127.0.0.1:8767",
             "its server changed (http://127.0.0.1:8765 -> http://127.0.0.1:8767)"),
            ("http://127.0.0.1:8765", "https://localhost",
             "its server changed (http://127.0.0.1:8765 -> https://localhost)"),
            ("http://127.0.0.1:8765", "http://127.0.0.1:8765/other", "its source changed")):
        then_entry = dataclasses.replace(entry, source=was + path)
        now_entry = dataclasses.replace(entry, source=now + (path if "other" not in now else ""))
        recorded = {"fingerprint": "x", "source": source_identity(then_entry, config)}
        assert freshness.stale_reasons(config, now_entry, recorded, versions)[0] == said
    # A [data] edit is named by its key, as check names it, not as "its source changed".
    cfg.write_text(cfg.read_text() + '[data]\necs_classes = ["ecs", "bm"]\n')
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert ('\n  data.ecs_classes ["ecs"] -> ["ecs", "bm"]: 3 crop(s) (crop1, crop2, crop3)\n'
            in err), err
    assert "its source changed" not in err


def test_a_build_warns_of_two_rows_that_read_the_same_data(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=96)}\n"]
    cfg = _project(tmp_path, rows)
    _build(cfg, "--render-only")  # the catalog is read (and warned about) before anything else
    err = capsys.readouterr().err
    assert (f"warning: {tmp_path / 'crops.csv'}: row 3 (crop2) reads the same data as crop1 "
            f"({BALL.format(r=96)}); both are analysed and counted as crops of their own") in err


def test_what_a_read_notes_is_a_warning_in_the_build_log(tmp_path, capsys):
    """A crop that has a bm class, read with the default ECS classes (ecs alone), is analysed on
    part of what the study counted as ECS: the build says so, naming the crop."""
    import numpy as np

    from sitegen.phantoms import make, write_crop

    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    classes = {"cell": ball.cells, "ecs": ball.ecs.astype(np.uint8),
               "bm": np.zeros(ball.ecs.shape, np.uint8)}
    path = write_crop(ball, tmp_path / "data", dataset="ph-1", crop="crop1", classes=classes)
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{path}\n"])
    assert _build(cfg) == 0
    assert ("  crop1: warning: the crop has class 'bm', which the ECS classes asked for ('ecs') "
            "leave out of the ECS") in capsys.readouterr().err


def test_anisotropic_voxels_are_named_whole_on_the_site(tmp_path):
    """The per-crop voxel_nm and the suite's voxel_nm hold a grid's largest edge (the study's
    columns); where the edges differ, a crop page shows the working voxel z,y,x, and the Results
    page names the native voxels of the two preparations whole, not by their largest edge."""
    rows = ["crop1,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=160&margin_nm=48&voxel_nm=24x8x8\n",
            "crop2,ph-1,Liver,Rapid HPF,,a,phantom:sphere?radius_nm=160&margin_nm=48&voxel_nm=8\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    page = (tmp_path / "site" / "crops" / "crop1.html").read_text()
    assert "working voxel z,y,x" in page and "24,16,16" in page
    assert "working voxel z,y,x" not in (tmp_path / "site" / "crops" / "crop2.html").read_text()
    suite = " ".join((tmp_path / "site" / "suite.html").read_text().split())
    assert ("Liver crops have label voxels of 24 × 8 × 8 nm (z, y, x) (Chemical) and 8 nm "
            "(Rapid HPF)") in suite


def test_crops_with_identical_results_are_warned_of(tmp_path, capsys):
    """The same data under two names (here a copy in another folder, which no source check can
    see) would count twice in the tables: their results agree to the bit, and the build says so.
    Two crops of different data give no such line. (And a region group of one preparation,
    which the region-matched table leaves out, is named on the Results page.)"""
    from sitegen.phantoms import make, write_crop

    rows = []
    for crop, radius, group in (("crop1", 128, ""), ("crop2", 128, ""), ("crop3", 112, "Lobule")):
        ball = make("sphere", radius_nm=radius, margin_nm=32, voxel_nm=16)
        path = write_crop(ball, tmp_path / crop, dataset="ph-1", crop=crop)
        rows.append(f"{crop},ph-1,Liver,Chemical,{group},a,{path}\n")
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if "identical results" in x]
    assert len(lines) == 1 and lines[0].startswith("warning: crops crop1, crop2 have identical "
                                                   "results (all "), lines
    assert lines[0].endswith("measured values): the same data listed twice? The tables count "
                             "them as 2 crops")
    results = " ".join((tmp_path / "site" / "results.html").read_text().split())
    assert ("Not in this table, because their crops are of one preparation only: Liver Lobule "
            "(1 Chemical crop).") in results


def test_a_source_listed_twice_is_warned_of_once(tmp_path, capsys):
    """Two rows of one source: the catalog's warning names them before the analysis, and
    their identical results, its consequence, are not warned of a second time."""
    rows = [f"crop{i},ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n" for i in (1, 2)]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    warnings = [x for x in capsys.readouterr().err.splitlines() if x.startswith("warning:")]
    assert len(warnings) == 1 and "row 3 (crop2) reads the same data as crop1" in warnings[0], (
        warnings)


def test_a_build_whose_log_reader_goes_away_still_finishes(tmp_path):
    """`sitegen build 2>&1 | head -1`: once head has its line, each further log line met a
    closed pipe, and the build stopped half-way with a BrokenPipeError. It now goes on, unlogged,
    and ends as it would have."""
    import subprocess
    import sys

    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    child = subprocess.Popen([sys.executable, "-m", "sitegen", "build", "--config", str(cfg)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path)
    child.stderr.readline()
    child.stderr.close()
    assert child.wait(timeout=600) == 0
    assert (tmp_path / "site" / "index.html").is_file()
    assert check(load_config(cfg)) == []


def test_a_source_written_another_way_for_the_same_folder_keeps_its_results(tmp_path, capsys):
    """../data/crop1, its absolute path and its file:// URL name one folder: rewriting the
    catalog from one to another keeps the results (the entry takes the new writing), where it
    used to analyse the crop again as 'its source changed'. A copy in another folder is another
    source, and is analysed again."""
    import shutil

    from sitegen.phantoms import make, write_crop

    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    path = write_crop(ball, tmp_path / "data", dataset="ph-1", crop="crop1")
    relative = Path(path).relative_to(tmp_path).as_posix()
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{relative}\n"])
    assert _build(cfg) == 0
    faces = Store(tmp_path / "results").read_per_crop()["patch_faces"].tolist()
    manifest = tmp_path / "results" / "manifest.json"
    for source in (str(path), Path(path).as_uri(), f"./{relative}"):
        _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{source}\n"])
        # check, before the build, says what the build will do (it used to say "rebuild them",
        # naming the source as a changed input); the rest is the rendered outputs, which
        # stamped the catalog's old text.
        lines = check(load_config(cfg))
        assert lines[0] == (
            f"manifest {manifest}: the catalog writes the source of 1 crop(s) another way than "
            "when they were analysed, naming the same folder (crop1); a build records the new "
            "writing and keeps their results, analysing nothing again"), source
        assert lines[1:] and all("is stale" in line and "catalog" in line and "rebuild" not in line
                                 for line in lines[1:]), lines
        capsys.readouterr()
        assert _build(cfg) == 0
        err = capsys.readouterr().err
        assert "analysis: 0 stale crop(s), 1 fresh" in err, (source, err)
        assert ("analysis: 1 crop(s) name the folder they named before, written another way"
                in err), source
        assert check(load_config(cfg)) == []
    shutil.copytree(tmp_path / "data", tmp_path / "copy")
    _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,copy/{Path(relative).relative_to('data')}\n"])
    # A copy is another source: check asks for the crop to be rebuilt.
    assert any("crop(s) were computed with source.source" in line and "rebuild them" in line
               for line in check(load_config(cfg)))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "its source changed: 1 crop(s) (crop1)" in err and "named before" not in err
    assert Store(tmp_path / "results").read_per_crop()["patch_faces"].tolist() == faces


def test_REV_identical_results_compares_the_real_valued_columns_of_any_two_crops():
    """Two crops are enough; the ids (integers, renumbered in a copy) do not enter; NaN equals
    NaN; a crop that differs in one real value is not named."""
    from sitegen.build import identical_results

    nan = float("nan")
    rows = pd.DataFrame({"crop": ["crop1", "crop2"], "patch_faces": [100, 101],
                         "ecs_frac": [0.25, 0.25], "gap_p50_nm": [nan, nan]})
    assert identical_results(rows) == [
        "crops crop1, crop2 have identical results (all 2 measured values): the same data "
        "listed twice? The tables count them as 2 crops"]
    # Crops the catalog already named as reading one source are not said again; a set that
    # only overlaps them is.
    assert identical_results(rows, [{"crop1", "crop2", "crop9"}]) == []
    assert len(identical_results(rows, [{"crop1", "crop9"}])) == 1
    rows.loc[1, "ecs_frac"] = 0.26
    assert identical_results(rows) == []
    assert identical_results(rows.iloc[:1]) == []


def test_REV_region_groups_of_one_preparation_and_mixed_native_voxels_are_named(tmp_path, capsys):
    """A group that holds both preparations is in the matched table and not listed as of one
    preparation; a preparation whose crops have an isotropic and an anisotropic voxel names each
    as it is; no kidney group, no PCT/DCT gloss; every crop grouped, the log says so."""
    rows = ["crop1,ph-1,Liver,Chemical,Lobule,a,phantom:sphere?radius_nm=160&margin_nm=48&voxel_nm=24x8x8\n",
            "crop2,ph-1,Liver,Rapid HPF,Lobule,a,phantom:sphere?radius_nm=160&margin_nm=48&voxel_nm=8\n",
            "crop3,ph-1,Liver,Chemical,Zone,a,phantom:sphere?radius_nm=160&margin_nm=48&voxel_nm=16\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    assert "(every crop in a region group)" in capsys.readouterr().err
    results = " ".join((tmp_path / "site" / "results.html").read_text().split())
    assert ("Not in this table, because their crops are of one preparation only: Liver Zone "
            "(1 Chemical crop).") in results
    suite = " ".join((tmp_path / "site" / "suite.html").read_text().split())
    assert ("Liver crops have label voxels of 16 nm or 24 × 8 × 8 nm (z, y, x) (Chemical) and "
            "8 nm (Rapid HPF)") in suite
    assert "proximal and the distal convoluted tubule" not in results + suite


def test_REV_empty_site_and_paper_folders_are_not_said_to_show_earlier_results(tmp_path, capsys):
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{tmp_path}/nowhere/crop1\n"]
    cfg = _project(tmp_path, rows)
    (tmp_path / "site").mkdir()
    (tmp_path / "paper" / "generated").mkdir(parents=True)
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    assert "all 1 crop(s) failed" in err and "still show the earlier results" not in err


def test_REV_a_failing_build_whose_log_reader_is_gone_still_exits_with_its_status(tmp_path):
    """The reader closes the pipe before the first line: every later line, and the error that
    closes the build, go nowhere, and the exit status is still the input error's (2)."""
    import subprocess
    import sys

    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{tmp_path}/nowhere/crop1\n"])
    child = subprocess.Popen([sys.executable, "-m", "sitegen", "build", "--config", str(cfg)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path)
    child.stderr.close()
    assert child.wait(timeout=600) == 2


def test_REV_a_render_only_build_brings_back_a_crop_the_catalog_lists_again(tmp_path, capsys):
    """Only a crop set aside because its re-analysis failed is held back from a build that does
    not analyse it: one set aside because the catalog left it out comes back with --render-only."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    (tmp_path / "crops.csv").write_text(HEADER + rows[1])
    assert _build(cfg, "--render-only") == 0
    (tmp_path / "crops.csv").write_text(HEADER + "".join(rows))
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 0
    assert "brought back from" in capsys.readouterr().err
    assert sorted(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1", "crop2"]


def test_a_render_only_build_quotes_the_data_settings_its_crops_were_read_with(tmp_path,
                                                                              capsys):
    """The [data] settings too: after an edit of ecs_classes or scale, a render-only build shows
    numbers read with the old ones, so Methods and the paper's switch quote those, with a
    warning, rather than describe a reading that never happened; check names the stale
    source; a crop that recorded none (imported rows) quotes the configuration."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    methods = tmp_path / "site" / "methods.html"
    numbers = tmp_path / "paper" / "generated" / "numbers.tex"
    assert 'data-ecs-classes="ecs"' in methods.read_text(encoding="utf-8")
    cfg.write_text(cfg.read_text() + '[data]\necs_classes = ["ecs", "bm", "ld"]\nscale = "s1"\n')
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 0
    err = capsys.readouterr().err
    assert ("warning: the store's crops were read with [data] ecs_classes = ('ecs',) (the "
            "configuration: ('ecs', 'bm', 'ld'))") in err
    assert ("warning: the store's crops were read with [data] scale = 's0' (the configuration: "
            "'s1')") in err
    page = methods.read_text(encoding="utf-8")
    assert 'data-ecs-classes="ecs"' in page and "read at level <code>s0</code>" in page
    assert "basement membrane\ncounts as ECS where it is annotated" not in page
    assert r"\SitegenEcsHasBmfalse" in numbers.read_text()
    assert any("data.ecs_classes" in line for line in check(load_config(cfg)))
    # Without records (the store's entries gone, as for imported rows) the configuration speaks.
    store = Store(tmp_path / "results")
    manifest = store.read_manifest()
    for entry in manifest["crops"].values():
        del entry["source"]
    store.write_manifest(manifest)
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 0
    assert "[data]" not in capsys.readouterr().err
    page = methods.read_text(encoding="utf-8")
    assert 'data-ecs-classes="ecs,bm,ld"' in page and "read at level <code>s1</code>" in page
    # Three classes are listed as a sentence lists them, not "a and b and c".
    assert "<code>ecs</code>, <code>bm</code> and <code>ld</code>" in page
    assert "basement membrane\ncounts as ECS where it is annotated" in page
    assert r"\SitegenEcsHasBmtrue" in numbers.read_text()


@pytest.mark.parametrize("url", ["user.github.io/repo/", "http://", "ftp://lab.org/site/",
                                 "https:///repo/", "https://[lab.org/site/",
                                 "https://lab.org:99999/site/"])
def test_a_malformed_site_address_stops_the_build_before_any_analysis(tmp_path, monkeypatch,
                                                                      capsys, url):
    """SITEGEN_SITE_URL names the published site: the Neuroglancer links' mesh source and the
    paper's address. One without an http(s) scheme and a host used to give broken links
    ('precomputed://user.github.io/repo/...') and a paper without the address, silently."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    monkeypatch.setenv("SITEGEN_SITE_URL", url)
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    assert f"SITEGEN_SITE_URL = {url!r}: not the address of a site" in err
    assert "Traceback" not in err and "analysis:" not in err
    assert not (tmp_path / "results" / "membrane_topology_per_crop.csv").exists()
    monkeypatch.setenv("SITEGEN_SITE_URL", "https://lab.github.io/ecs-study/")
    assert _build(cfg) == 0


def test_a_render_of_a_store_that_holds_none_of_the_catalogs_crops_moves_nothing(tmp_path,
                                                                               capsys):
    """--render-only with another project's store (a --results without its --config) used to
    set every crop of it aside and then fail with nothing to render; now it is refused first,
    and the store is left exactly as it was."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    other = tmp_path / "other.csv"
    other.write_text(HEADER + f"crop7,ph-1,Liver,Chemical,,a,{BALL.format(r=80)}\n")
    store = Store(tmp_path / "results")
    before = {p.relative_to(store.root): p.read_bytes() for p in store.root.rglob("*")
              if p.is_file()}
    capsys.readouterr()
    assert _build(cfg, "--render-only", "--catalog", str(other)) == 2
    err = capsys.readouterr().err
    assert (f"--render-only: the store {store.root} holds 1 crop(s), none of them in the "
            f"catalog {other} (e.g. crop1), so there is nothing to render") in err
    assert "Nothing was moved" in err and "set aside" not in err
    after = {p.relative_to(store.root): p.read_bytes() for p in store.root.rglob("*")
             if p.is_file()}
    assert after == before
    # A full build with that catalog is a new study in the same store: crop1 is set aside.
    assert _build(cfg, "--catalog", str(other)) == 0
    assert store.list_crops() == ["crop7"]


def test_a_build_at_its_own_roughness_scales_tests_and_shows_them(tmp_path):
    """[suite] roughness_scales_nm = [40, 80]: the suite's statistics test the roughness at 40
    and 80 nm, and the crop pages show both, each with its own tooltip; before, every table
    and page named only the study's 30, 60 and 120 nm, so the roughness dropped out of the
    statistics, the figure and the crop pages without a word. The Methods page counts the
    measures the tables test (21: the study's 22 with two scales for its three)."""
    import re

    ball = "phantom:sphere?radius_nm={r}&margin_nm=160&voxel_nm=16&seed={s}"
    rows = [f"crop{k},ph-1,Liver,{prep},,a,{ball.format(r=r, s=k)}\n"
            for k, (prep, r) in enumerate((("Chemical", 160), ("Chemical", 176),
                                           ("Rapid HPF", 192), ("Rapid HPF", 208)), start=1)]
    cfg = _project(tmp_path, rows)
    cfg.write_text(cfg.read_text() + "[suite]\nroughness_scales_nm = [40.0, 80.0]\n")
    assert _build(cfg) == 0
    stats = pd.read_csv(tmp_path / "results" / "tables" / "suite_stats_native.csv")
    rough = stats[stats["column"].str.startswith("roughness")]
    assert set(rough["column"]) == {"roughness_rms_nm_p40", "roughness_rms_nm_p80"}
    assert set(rough["label"]) == {"rough 40nm", "rough 80nm"}
    page = (tmp_path / "site" / "crops" / "crop1.html").read_text(encoding="utf-8")
    for scale in (40, 80):
        assert f"roughness at {scale} nm (nm)" in page
        assert f"smoothed at {scale} nm (Gaussian scale; [suite] roughness_scales_nm)" in page
    assert "roughness at 30 nm" not in page and "roughness at 60 nm" not in page
    suite = (tmp_path / "site" / "suite.html").read_text(encoding="utf-8")
    assert "roughness at 40 nm (nm)" in suite
    methods = re.sub(r"<[^>]+>", "", (tmp_path / "site" / "methods.html").read_text("utf-8"))
    assert "The tables test up to 21 measures" in " ".join(methods.split())
    assert check(load_config(cfg)) == []


def test_the_suites_figures_are_measured_again_when_one_is_missing_or_the_phantoms_changed(
        tmp_path, monkeypatch):
    """A suite figure the store lacks (records current) measures the suite's half alone again;
    the phantom generator is both halves' input; the suite is measured at the configured
    surface Gaussian. (Both measurements stood in for, as in the test above.)"""
    import sitegen.phantoms.layout as layout

    stood = _StoodInMeasurements(tmp_path, monkeypatch)
    cfg, base, store, measure, sigmas = (stood.cfg, stood.base, stood.store, stood.measure,
                                         stood.sigmas)
    assert measure() == (0, 0)
    entry = store.read_manifest()["store"]["measurements"]
    entry["figures"].pop("suite_sphere_area_factor")
    store.update_manifest(key="measurements", entry=entry)
    assert measure() == (0, 1) and measure() == (0, 0)
    monkeypatch.setattr(layout, "generator_hash", lambda: "f" * 12)
    assert measure() == (1, 1) and measure() == (0, 0)
    cfg.write_text(base + "[analysis]\nsurface_sigma_vox = 2.0\n")
    assert measure() == (1, 1) and sigmas[-1] == 2.0
    # A figure of neither half's (a key since renamed) is not carried along.
    entry = store.read_manifest()["store"]["measurements"]
    entry["figures"]["suite_renamed_long_ago"] = 1.0
    entry["figures"]["flat_renamed_long_ago"] = 1.0
    entry["suite_code_version"] = "0+suite.old"
    store.update_manifest(key="measurements", entry=entry)
    assert measure() == (0, 1)
    figures = store.read_manifest()["store"]["measurements"]["figures"]
    assert "suite_renamed_long_ago" not in figures and "flat_renamed_long_ago" not in figures


def test_a_crop_whose_cells_meshes_are_gone_is_named_by_check_and_analysed_again(tmp_path,
                                                                                   capsys):
    """crops/<crop>/cells.npz holds the crop's cells' meshes for its Neuroglancer link. Removed
    by hand, the build took the crop for fresh and the site's link named cells whose meshes it
    no longer had, and check said all agreed. Now check names the crop, and the next build
    analyses it again (one crop; the other is left as it is)."""
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    kept = store.crop_file("crop1", "mesh.npz").stat()
    store.crop_file("crop2", "cells.npz").unlink()
    assert (f"store {store.root}: the stored files of 1 crop(s) are missing or cannot be read "
            "(crop2); rebuild them") in check(load_config(cfg))
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "analysis: 1 stale crop(s), 1 fresh" in err and "its stored files are incomplete" in err
    assert store.crop_file("crop2", "cells.npz").is_file()
    again = store.crop_file("crop1", "mesh.npz").stat()
    assert (again.st_ino, again.st_mtime_ns) == (kept.st_ino, kept.st_mtime_ns)
    assert check(load_config(cfg)) == []


def test_crops_read_from_a_folder_are_said_to_come_from_outside_the_bucket(tmp_path, capsys):
    """A project's own crop, on disk, is counted apart from the phantoms and from CellMap's
    bucket (crop_provenance's 'elsewhere'): the site's provenance note and the paper's count,
    which the methods text reads to say whether the data are CellMap's, both say 1 of the 2;
    and with both crops its own, the Overview no longer says it shows CellMap's volumes."""
    from sitegen.phantoms import make, write_crop
    from sitegen.render.paper import read_numbers

    ball = make("sphere", radius_nm=128, margin_nm=32, voxel_nm=16)
    path = write_crop(ball, tmp_path / "data", dataset="ph-1", crop="crop1")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{path}\n",
                              f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"])
    assert _build(cfg) == 0
    numbers = read_numbers(tmp_path / "paper" / "generated" / "numbers.tex")
    assert (numbers["NCropsElsewhere"], numbers["NCropsSynthetic"], numbers["NCrops"]) == (
        "1", "1", "2")
    html = (tmp_path / "site" / "methods.html").read_text(encoding="utf-8")
    note = " ".join(html.split(' class="provenance"', 1)[1].split("</p>", 1)[0].split())
    assert ("1 of the 2 crops of this build was read from outside the CellMap bucket, from the "
            "sources its catalog names (in CellMap's layout).") in note
    # One crop of the two is CellMap-like (a phantom in its layout): the Overview still names
    # CellMap's volumes. With both crops of its own it names the catalog's instead.
    overview = " ".join((tmp_path / "site" / "index.html").read_text(encoding="utf-8").split())
    assert "in CellMap FIB-SEM" in overview
    path2 = write_crop(make("sphere", radius_nm=96, margin_nm=32, voxel_nm=16), tmp_path / "data",
                       dataset="ph-1", crop="crop2")
    (tmp_path / "crops.csv").write_text(
        "crop,dataset,tissue,prep,region_group,anatomy,source\n"
        f"crop1,ph-1,Liver,Chemical,,a,{path}\ncrop2,ph-1,Liver,Rapid HPF,,b,{path2}\n")
    assert _build(cfg) == 0
    overview = " ".join((tmp_path / "site" / "index.html").read_text(encoding="utf-8").split())
    assert ("the extracellular space (ECS) in the volumes this project's catalog names, prepared "
            "by") in overview.replace("&#39;", "'")
    assert "CellMap FIB-SEM" not in overview
    assert "Both crops of this build were read from outside the CellMap bucket" in overview


def test_a_build_warns_that_a_compiled_pdf_shows_other_numbers(tmp_path, capsys):
    """The build writes the paper's .tex files but compiles nothing (it needs no TeX): a
    wrapper.pdf beside them that it cannot vouch for is named, with the command that compiles
    it again, rather than left to pass for the new numbers."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    assert "wrapper.pdf" not in capsys.readouterr().err
    (tmp_path / "paper" / "generated" / "wrapper.pdf").write_bytes(b"%PDF-1.5 older numbers")
    assert _build(cfg, "--render-only") == 0
    assert ("generated/wrapper.pdf has no readable record of what it was compiled from "
            "(wrapper.inputs.json), so it may show other numbers than the .tex files beside it; "
            "`sitegen paper --pdf` compiles it again") in capsys.readouterr().err


def test_a_pdf_the_paper_verb_compiled_is_compiled_again_by_a_build_that_changes_its_numbers(
        tmp_path, capsys):
    """Once `sitegen paper --pdf` has compiled the paper, a build that gives it new numbers
    compiles it again (where TeX is), so the project's PDF never shows other numbers than its
    site, and --strict and check, which fail on a stale PDF, pass."""
    import shutil

    from conftest import missing_tool
    from sitegen.check import check
    from sitegen.config import load_config
    from sitegen.render.latexmk import pdf_staleness

    if shutil.which("latexmk") is None:
        missing_tool("TeX (latexmk) is not installed")
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    assert main(["paper", "--pdf", "--config", str(cfg)]) == 0
    out = tmp_path / "paper" / "generated"
    assert pdf_staleness(out) is None
    (tmp_path / "crops.csv").write_text(HEADER + f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"
                                        f"crop2,ph-2,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n")
    capsys.readouterr()
    assert _build(cfg, "--strict") == 0
    err = capsys.readouterr().err
    assert f"paper: {out / 'wrapper.pdf'} was compiled from another version of " in err
    assert f"compiling it again ...\npaper: compiled {out / 'wrapper.pdf'}\n" in err
    assert pdf_staleness(out) is None
    assert check(load_config(cfg)) == []


def test_files_added_to_a_built_site_are_named_by_check_and_never_deleted_by_a_build(tmp_path,
                                                                                   capsys):
    """A build replaces the whole site folder: a page or a folder put into a built site by hand
    would go without a word. check names them, and a build refuses the folder, before any
    analysis, until they are moved out; the tracked README is not such a file."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    site = tmp_path / "site"
    (site / "README.md").write_text("the site is built here\n")
    assert check(load_config(cfg)) == []
    (site / "extra.html").write_text("<p>mine</p>")
    (site / "notes").mkdir()
    (site / "notes" / "a.txt").write_text("mine too")
    assert check(load_config(cfg)) == [
        f"site {site}: 2 file(s) that its render did not write (extra.html, notes/a.txt); a "
        "build replaces the whole folder, so it refuses to while they are there: move them "
        "out, or delete them"]
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 2
    assert ("the folder holds 2 file(s) its last build did not write (e.g. 'extra.html')"
            in capsys.readouterr().err)
    assert (site / "extra.html").is_file() and (site / "notes" / "a.txt").is_file()
    (site / "extra.html").unlink()
    shutil.rmtree(site / "notes")
    (site / ".DS_Store").write_bytes(b"\0")   # a desktop's file: not a page added, and harmless
    assert _build(cfg, "--render-only") == 0
    assert (site / "README.md").read_text() == "the site is built here\n"


def test_a_measurement_that_fails_is_named_as_that_step_with_its_settings(tmp_path, capsys,
                                                                         monkeypatch):
    """The method's own figures are measured on sitegen's phantoms after the crops: where the
    settings leave a phantom without a surface, the error named "cell 1", a cell of no crop of
    the catalog; it now names the step and the settings it ran at."""
    from sitegen.analysis import calibration
    from sitegen.errors import SitegenError

    def no_patch(params):
        raise SitegenError("cell 1 has no ECS-facing membrane (the ECS holds 86400 working "
                           "voxel(s))")

    monkeypatch.setattr(calibration, "measurement_figures", no_patch)
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 2
    err = capsys.readouterr().err
    assert ("sitegen build: error: measuring Metric 8's figures on sitegen's phantoms failed at "
            "this configuration's [analysis] values, which the catalog's crops are analysed with "
            "too (cell 1 has no ECS-facing membrane (the ECS holds 86400 working voxel(s))); "
            "check those values") in err
    assert "Traceback" not in err
    # A bug of sitegen's is not blamed on the settings.
    monkeypatch.setattr(calibration, "measurement_figures",
                        lambda params: {}["no such figure"])
    assert _build(cfg) == 2
    assert ("measuring Metric 8's figures on sitegen's phantoms met an unexpected KeyError: "
            "'no such figure' (a sitegen bug: please report it with this configuration's "
            "[analysis] values)") in capsys.readouterr().err


def test_a_crop_that_runs_out_of_memory_is_told_so_not_called_a_bug(tmp_path, capsys,
                                                                   monkeypatch):
    """A parameter that passes validation can still ask for more memory than the machine has (a
    bbox_pad_vox of 3000 asked for 819 GiB): the crop fails with that said, and without the
    "sitegen bug" wording kept for what no input explains; the other crops go on."""
    real = build_mod.analyze_entry

    def hungry(config, catalog, entry, **kwargs):
        if entry.crop == "crop2":
            raise MemoryError("Unable to allocate 819. GiB for an array")
        if entry.crop == "crop3":
            raise MemoryError()   # Python's own, which says nothing
        return real(config, catalog, entry, **kwargs)

    monkeypatch.setattr(build_mod, "analyze_entry", hungry)
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
                              f"crop2,ph-2,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n",
                              f"crop3,ph-3,Liver,Rapid HPF,,c,{BALL.format(r=112)}\n"])
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert ("crop2: FAILED: out of memory (Unable to allocate 819. GiB for an array): this crop, "
            "at these parameters (a [data] scale or [analysis] bbox_pad_vox that makes its "
            "arrays larger)") in err
    assert "crop3: FAILED: out of memory (an allocation failed): this crop" in err
    assert "sitegen bug" not in err
    assert sorted(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1"]
    # With keys set away from their defaults, the message names them, the likeliest cause (a
    # reviewer's surface_sigma_vox = 1e9 was blamed on bbox_pad_vox and the scale).
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n"
                   "[suite]\nnarrow_width_nm = 50.0\n")
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert ("crop2: FAILED: out of memory (Unable to allocate 819. GiB for an array): this crop, "
            "at these parameters (set away from the defaults: [analysis] protrusion_sigma_nm = "
            "40.0, [suite] narrow_width_nm = 50.0), needs more memory") in err, err


def test_the_rows_follow_the_catalogs_order_whatever_order_the_crops_were_stored_in(tmp_path):
    """Local workers and a Dask cluster store each crop as it finishes, and a --crop build
    stores its crops first. The per-crop rows, the suite's rows, the site's per-crop download
    and the paper's per-crop table follow the catalog's order all the same, so that two builds
    of one catalog write the same files.
    A catalog that lists its crops in another order reorders them, even with --render-only."""
    import pandas as pd

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg, "--crop", "crop2") == 0     # crop2 is stored first
    assert _build(cfg) == 0                        # then crop1
    store = Store(tmp_path / "results")

    def order() -> dict[str, list[str]]:
        tex = (tmp_path / "paper" / "generated" / "table-per-crop.tex").read_text()
        return {"store": store.read_per_crop()["crop"].tolist(),
                "suite": store.read_suite("native_topology")["crop"].tolist(),
                "site": pd.read_csv(tmp_path / "site" / "tables" / "per_crop.csv")["crop"].tolist(),
                "paper": sorted(("crop1", "crop2"), key=tex.index)}

    assert order() == {k: ["crop1", "crop2"] for k in ("store", "suite", "site", "paper")}
    (tmp_path / "crops.csv").write_text(HEADER + rows[1] + rows[0])
    assert _build(cfg, "--render-only") == 0
    assert order() == {k: ["crop2", "crop1"] for k in ("store", "suite", "site", "paper")}
    assert check(load_config(cfg)) == []


def test_a_patch_within_the_trim_of_the_crops_faces_is_named_in_the_log(tmp_path, capsys):
    """Two slabs 96 nm wide: every vertex of the patch lies within sigma_d = 60 nm of a crop
    face, so no vertex is kept for curvature and protrusion. The crop is still analysed (its
    gap and geometry stand), and the log says why its |H| and |d| are empty; a ball in the
    middle of its crop (pressed into a second cell) keeps its vertices and gets no warning."""
    from sitegen import phantoms

    ph = phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=96.0, voxel_nm=8.0)
    thin = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop1", levels=1)
    cfg = _project(tmp_path, [f"crop1,ds,Liver,Chemical,,a,{thin}\n",
                              f"crop2,ph-1,Liver,Rapid HPF,,b,{PRESSED_BALL.format(r=128)}\n"])
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    rows = Store(tmp_path / "results").read_per_crop().set_index("crop")
    assert rows.loc["crop1", "n_curvature_kept"] == 0 and rows.loc["crop1", "n_deviation_kept"] == 0
    assert rows.loc["crop1", "patch_faces"] > 0 and pd.isna(rows.loc["crop1", "abs_curvature_p50_nm-1"])
    assert rows.loc["crop2", "n_curvature_kept"] > 0
    assert (f"crop1: warning: no vertex of its {rows.loc['crop1', 'patch_faces']} patch faces is "
            "kept for curvature and protrusion: the patch lies within the trim of the crop's "
            "faces (sigma_d, Methods section 7), so those columns are empty") in err
    assert "crop2: warning" not in err


def test_an_ecs_class_that_no_crop_has_is_named_and_one_that_some_crop_has_is_not(tmp_path, capsys):
    """A class one crop lacks is normal (bm is annotated only where there is basement membrane),
    but one that no analysed crop has is most likely misspelt: the build says so, naming the
    classes the crops do have. Here crop2 has a bm class and crop1 has none."""
    from sitegen import phantoms

    ph = phantoms.make("packed_cells", n_cells=6, size_nm=640.0, gap_nm=48.0, voxel_nm=16.0, seed=2)
    bm = np.zeros(ph.ecs.shape, np.uint8)
    bm[:2] = ph.ecs[:2]
    plain = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop1", levels=1)
    with_bm = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop2", levels=1,
                                  classes={"cell": ph.cells, "ecs": ph.ecs, "bm": bm})
    cfg = _project(tmp_path, [f"crop1,ds,Liver,Chemical,,a,{plain}\n",
                              f"crop2,ds,Liver,Rapid HPF,,a,{with_bm}\n"])
    cfg.write_text(cfg.read_text() + '[data]\necs_classes = ["ecs", "bm", "BM"]\n')
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert ("warning: [data] ecs_classes names 'BM', which none of the 2 analysed crops has (a "
            "misspelt class? the crops have 'bm', 'ecs')") in err
    assert "names 'bm'" not in err and "names 'ecs'" not in err
    # A render-only build says the same from the store's records, without reading a crop.
    assert _build(cfg, "--render-only") == 0
    assert "ecs_classes names 'BM', which none of the 2 analysed crops has" in capsys.readouterr().err
    # A class added since the crops were read was never asked for: a render-only build says the
    # crops were read with other settings, and does not call the new class misspelt.
    cfg.write_text(cfg.read_text().replace('"BM"]', '"BM", "ld"]'))
    assert _build(cfg, "--render-only") == 0
    err = capsys.readouterr().err
    assert "the store's crops were read with [data] ecs_classes" in err
    assert "names 'ld'" not in err and "names 'BM'" in err


# Added after a mutation review of the session's changes (see the commit).
# Kills b3 (the refusal's '>' made '>=': the limit is "more than half", as the message says) and
# b5 (every ECS voxel counted, not only those in a cell: a crop whose ECS outside the cells is
# larger than half its cells, an ordinary crop, would be refused).

def test_an_ecs_over_exactly_half_the_cells_is_read_and_one_voxel_more_fails(monkeypatch):
    from sitegen import build

    cells = np.zeros((2, 2, 4), np.uint32)
    cells[0] = 7                                  # 8 cell voxels, the flat indices 0-7
    held = {}

    def crop_with(k: int):
        ecs = np.zeros(cells.shape, bool)
        ecs.flat[:k] = True                       # k of the 8 cell voxels also ECS
        ecs.flat[8:] = True                       # and all 8 voxels outside the cells
        return types.SimpleNamespace(cells=cells, ecs=ecs, url="mem://crop1")

    monkeypatch.setattr(build, "locate", lambda *a, **k: "mem://crop1")
    monkeypatch.setattr(build, "open_crop", lambda *a, **k: held["crop"])
    config = types.SimpleNamespace(data=types.SimpleNamespace(
        ecs_classes=["ecs"], scale="s0", read_timeout_s=1.0))
    held["crop"] = crop_with(4)                   # 4 of 8: exactly half, not more
    assert build.read_crop(config, None, None) is held["crop"]
    held["crop"] = crop_with(5)                   # 5 of 8: more than half
    with pytest.raises(CropReadError, match=re.escape(
            "mem://crop1: the ECS ('ecs') covers 5 of the 8 voxels labelled as a cell")):
        build.read_crop(config, None, None)


# Added after a mutation review of the session's changes (see the commit).
# Kills t3 (the protrusion column read from n_curvature_kept): with calibrated iterations the
# protrusion trim is wider than the curvature's (sigma_d sqrt(N / N_pub)), so a crop can keep
# vertices for |H| and none for |d|; the log then names protrusion alone. Slabs 192 nm wide
# keep 16 vertices for curvature and none for protrusion (measured: 98 patch faces).

def test_a_patch_within_the_protrusion_trim_only_is_named_for_protrusion_alone(tmp_path, capsys):
    from sitegen.store import Store

    ph = phantoms.make("slabs", gap_nm=32.0, thickness_nm=64.0, width_nm=192.0, voxel_nm=8.0)
    wide = phantoms.write_crop(ph, tmp_path / "data", dataset="ds", crop="crop1", levels=1)
    cfg = _project(tmp_path, [f"crop1,ds,Liver,Chemical,,a,{wide}\n",
                              f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"])
    cfg.write_text(cfg.read_text() + '[analysis]\nprotrusion_iterations = "calibrated"\n')
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    rows = Store(tmp_path / "results").read_per_crop().set_index("crop")
    assert rows.loc["crop1", "n_curvature_kept"] > 0 and rows.loc["crop1", "n_deviation_kept"] == 0
    assert (f"crop1: warning: no vertex of its {rows.loc['crop1', 'patch_faces']} patch faces is "
            "kept for protrusion: the patch lies within the trim") in err, err
    assert "kept for curvature" not in err


def _fragment_crop(tmp_path):
    """Two balls (cells 1 and 2, 112 nm) in ECS, and 1 % of the ECS voxels labelled 3,
    scattered: the label with the largest ECS interface is a spray of single voxels, which
    vanishes on the 16 nm working grid (a block of 2^3 voxels holds 4 of them almost never)."""
    import dataclasses

    z, y, x = np.indices((96, 96, 96))
    cells = np.zeros((96, 96, 96), np.uint32)
    cells[(z - 48) ** 2 + (y - 48) ** 2 + (x - 20) ** 2 <= 14 ** 2] = 1
    cells[(z - 48) ** 2 + (y - 48) ** 2 + (x - 76) ** 2 <= 14 ** 2] = 2
    spray = (np.random.default_rng(0).random(cells.shape) < 0.01) & (cells == 0)
    cells[spray] = 3
    ph = phantoms.make("sphere", radius_nm=112.0, margin_nm=32.0, voxel_nm=8.0)
    return phantoms.write_crop(dataclasses.replace(ph, cells=cells, ecs=cells == 0),
                               tmp_path / "bucket", dataset="ds", crop="crop1")


def test_the_catalog_can_name_the_cell_to_analyse(tmp_path, capsys):
    """SPEC step 1: "a caller may also name the cell". A crop whose largest-interface label is a
    scattered fragment fails, and its error says how to name another cell; named in the
    catalog's cell_id, that cell is analysed, the crop's page, Methods and the paper say so, and
    check agrees. Naming another cell re-analyses that crop alone, for that reason; a cell the
    crop lacks is an error of that crop, naming the field, and the others keep their results."""
    source = _fragment_crop(tmp_path)
    header = HEADER.rstrip("\n") + ",cell_id\n"
    other = BALL.format(r=96)
    cfg = _project(tmp_path, [])
    (tmp_path / "crops.csv").write_text(header + f"crop1,ds,Liver,Chemical,,a,{source},\n"
                                        f"crop2,ph-1,Liver,Rapid HPF,,b,{other},\n")
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert "crop1: FAILED: cell 3 vanishes on the 16 nm working grid" in err
    assert "the catalog's column 'cell_id' can name another cell of the crop to analyse" in err

    def catalog(cell):
        (tmp_path / "crops.csv").write_text(header + f"crop1,ds,Liver,Chemical,,a,{source},{cell}\n"
                                            f"crop2,ph-1,Liver,Rapid HPF,,b,{other},\n")

    catalog(2)
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    rows = store.read_per_crop().set_index("crop")
    assert int(rows.loc["crop1", "cell_id"]) == 2
    page = (tmp_path / "site" / "crops" / "crop1.html").read_text()
    assert "analysed cell (id), named by the catalog" in page
    assert "named by the catalog" not in (tmp_path / "site" / "crops" / "crop2.html").read_text()
    methods = " ".join(re.sub(r"<[^>]+>", "", (tmp_path / "site" / "methods.html").read_text()).split())
    assert "In crop1 the catalog names the cell instead (cell 2), and its page says so." in methods
    numbers = (tmp_path / "paper" / "generated" / "numbers.tex").read_text()
    assert "\\SitegenNamedCellstrue" in numbers
    assert "\\providecommand{\\SitegenNamedCells}{crop1 (cell~2)}" in numbers
    assert check(load_config(cfg)) == []
    faces = int(rows.loc["crop1", "patch_faces"])

    catalog(1)
    capsys.readouterr()
    assert _build(cfg) == 0
    err = capsys.readouterr().err
    assert "the catalog's cell_id changed" in err
    # The wider suite measures the whole crop, whichever cell: its rows stay.
    assert "crop1: cell 1" in err and "Metric 8 alone, its wider-suite rows are fresh" in err
    assert "crop2" not in " ".join(line for line in err.splitlines() if "cell_id changed" in line)
    rows = Store(tmp_path / "results").read_per_crop().set_index("crop")
    assert int(rows.loc["crop1", "cell_id"]) == 1
    # The balls are alike (1 and 2 are a voxel apart from mirror images): patches of a size.
    assert abs(int(rows.loc["crop1", "patch_faces"]) - faces) < 0.2 * faces
    # With the column emptied again, check names the catalog as what changed (it said "which
    # this sitegen no longer records", as of a field sitegen had dropped).
    catalog("")
    said = [p for p in check(load_config(cfg)) if "source.cell_id" in p]
    assert len(said) == 1 and ("1 crop(s) were computed with source.cell_id = 1, which the "
                               "catalog and configuration no longer give (crop1)") in said[0]

    catalog(99)
    capsys.readouterr()
    assert _build(cfg) == 1
    err = capsys.readouterr().err
    assert "crop1: FAILED: cell 99 is not in the crop (cells present: 1, 2, 3) (the cell the " \
           "catalog's field 'cell_id' names)" in err
    assert "crop1: FAILED: crop1:" not in err   # the line names the crop once
    assert set(Store(tmp_path / "results").read_per_crop()["crop"]) == {"crop2"}


def test_a_crop_without_a_named_cell_keeps_its_fingerprint():
    """The cell_id goes into a crop's identity only where the catalog names one, so that adding
    the column leaves every other crop's stored results fresh."""
    from sitegen.catalog import CatalogEntry
    from sitegen.config import parse_config

    cfg = parse_config({}, root=ROOT, where="(test)")
    plain = CatalogEntry("c1", "ds", "Liver", "Chemical", "", "", BALL.format(r=96), 2)
    empty = CatalogEntry("c1", "ds", "Liver", "Chemical", "", "", BALL.format(r=96), 2,
                         extras={"cell_id": ""})
    named = CatalogEntry("c1", "ds", "Liver", "Chemical", "", "", BALL.format(r=96), 2,
                         extras={"cell_id": "4"})
    assert freshness.source_identity(plain, cfg) == freshness.source_identity(empty, cfg)
    assert "cell_id" not in freshness.source_identity(plain, cfg)
    assert freshness.source_identity(named, cfg)["cell_id"] == 4
    assert freshness.crop_fingerprint(plain, cfg, "v") == freshness.crop_fingerprint(empty, cfg, "v")
    assert freshness.crop_fingerprint(plain, cfg, "v") != freshness.crop_fingerprint(named, cfg, "v")
    # The wider suite measures the whole crop, whichever cell is analysed: not re-run for it.
    assert freshness.suite_fingerprint(plain, cfg, "s") == freshness.suite_fingerprint(named, cfg, "s")


@pytest.mark.parametrize("setting", ['scale = "s9"', 'ecs_classes = ["esc"]'])
def test_a_setting_a_phantom_cannot_meet_fails_the_crop_and_keeps_its_cache(tmp_path, capsys,
                                                                            setting):
    """A [data] scale or ECS class that no phantom has is the settings' fault, not the cache's:
    the crop fails once, saying so, and its cached phantom is not made again (it was, with a
    message that blamed the cache, and failed the same way after)."""
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    made = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("*") if p.is_file()}
    cfg.write_text(cfg.read_text() + f"[data]\n{setting}\n")
    capsys.readouterr()
    assert _build(cfg) == 2   # every crop failed
    err = capsys.readouterr().err
    assert "could not be read" not in err and "made again" not in err, err
    assert "crop1: FAILED: " in err and "the cached phantom reads as it was made, and is " \
        "kept: a phantom holds scale level s0 (and coarser) and the ECS class 'ecs'" in err, err
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("*")
            if p.is_file()} == made


def test_a_damaged_cached_phantom_is_made_again(tmp_path, capsys):
    """read_crop: the phantom cache is sitegen's own copy of a recipe, so a chunk damaged on
    disk (overwritten with noise here) is not a failure of the crop: it is made again, once,
    and said. It used to fail every --force build, while its message advised --force."""
    import numpy as np

    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    assert _build(cfg) == 0
    row = Store(tmp_path / "results").read_per_crop().iloc[0].to_dict()
    # The chunks of the arrays' full-resolution level (not their metadata files).
    chunks = [p for p in (tmp_path / "cache").rglob("*") if p.is_file() and "s0" in p.parts
              and not p.name.startswith((".z", "zarr"))]
    assert chunks
    chunks[0].write_bytes(np.random.default_rng(1).bytes(chunks[0].stat().st_size or 64))
    capsys.readouterr()
    assert _build(cfg, "--force") == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert "crop1: its cached phantom could not be read (" in err and "); made again" in err, err
    assert "FAILED" not in err
    # The same recipe, made again: the same row.
    again = Store(tmp_path / "results").read_per_crop().iloc[0].to_dict()
    assert {k: again[k] for k in ("patch_faces", "abs_curvature_p50_nm-1")} == {
        k: row[k] for k in ("patch_faces", "abs_curvature_p50_nm-1")}


def test_a_crop_too_thin_for_any_cell_says_so_not_that_another_cell_would_do(tmp_path, capsys):
    """A crop 4 voxels of 8 nm thick is 2 voxels of the 16 nm working grid. A slab that thick,
    smoothed by sigma = 1.5 voxels, reaches erf(2 / (2 sqrt(2) 1.5)) = 0.495 at its middle, under
    the level 0.5, and every cell of the crop lies inside such a slab: no cell can be surfaced,
    so the error says that, not that the catalog's cell_id could name another cell. A crop 6
    voxels (3 working voxels) thick is not said to be too thin (erf(3 / (2 sqrt(2) 1.5)) = 0.68)."""
    import math
    from types import SimpleNamespace

    from sitegen.build import _cell_hint
    from sitegen.config import load_config
    from sitegen.errors import AnalysisError

    assert math.erf(2 / (2 * math.sqrt(2) * 1.5)) < 0.5 < math.erf(3 / (2 * math.sqrt(2) * 1.5))
    config = load_config(_project(tmp_path, []))
    entry = SimpleNamespace(cell_id=None)
    exc = AnalysisError("cell 1 cannot be surfaced: smoothed mask never crosses level 0.5: "
                        "object too thin to surface")
    thin = SimpleNamespace(shape=(64, 4, 64), voxel_size_nm=(8.0, 8.0, 8.0))
    assert _cell_hint(entry, exc, thin, config) == (
        "; the crop itself is 32 nm thick along y, 2 voxel(s) of the 16 nm working grid, and no "
        "cell that thin can be surfaced: smoothed by [analysis] surface_sigma_vox = 1.5, even a "
        "slab 2.02 voxels thick stays under the level 0.5")
    thicker = SimpleNamespace(shape=(64, 6, 64), voxel_size_nm=(8.0, 8.0, 8.0))
    assert "cell_id' can name another cell" in _cell_hint(entry, exc, thicker, config)


def test_the_failed_crops_are_listed_in_the_catalogs_order(tmp_path, capsys):
    """A crop whose server cannot be reached fails before the others are read, so the crops
    finish out of the catalog's order; the closing line lists the failures in the catalog's."""
    import socket

    with socket.socket() as s:   # a port nothing listens on once it is closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop5,ds,Liver,Chemical,,a,{tmp_path}/gone/crop5\n",
            f"crop6,ds,Liver,Chemical,,a,http://127.0.0.1:{port}/ds.zarr/crop6\n"]
    assert _build(_project(tmp_path, rows)) == 1
    err = capsys.readouterr().err
    # crop6 fails first, at the look at its server, and crop5 when it is read.
    assert err.index("stale crop(s) are not read: crop6") < err.index("crop5: FAILED")
    assert "2 of 3 crops failed: crop5, crop6" in err
