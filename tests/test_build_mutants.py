"""Contracts of ``sitegen build`` (sitegen/build.py) that the rest of the suite left unpinned:
each test states the documented behaviour it holds the build to.

Most tests start from one small two-crop phantom project, built once for the module and copied
for each test, so that each costs a build or two of already-analysed crops."""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from sitegen import build as build_mod
from sitegen import freshness, recording
from sitegen.check import check
from sitegen.config import load_config
from sitegen.store import Store
from test_build import BALL, HEADER, _build, _project

ROWS = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
        f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]


@pytest.fixture(scope="module")
def _built(tmp_path_factory):
    root = tmp_path_factory.mktemp("built")
    cfg = _project(root, ROWS)
    assert _build(cfg) == 0
    return root


@pytest.fixture
def project(_built, tmp_path):
    """A copy of the built two-crop project: (its folder, its sitegen.toml)."""
    root = tmp_path / "p"
    shutil.copytree(_built, root, symlinks=True)
    return root, root / "sitegen.toml"


def _log(capsys, cfg, *extra, status=0):
    capsys.readouterr()
    assert _build(cfg, *extra) == status
    return capsys.readouterr().err


def test_an_analysis_key_the_suite_does_not_use_runs_metric8_alone(project, capsys,
                                                                    monkeypatch):
    """README: 'an [analysis] key the suite does not use runs Metric 8 alone': the wider suite
    (most of a crop's time) is not computed at all, and its stored rows are kept."""
    import sitegen.analysis.suite as suite_mod

    root, cfg = project
    store = Store(root / "results")
    suite_before = {c: store.read_crop_suite(c) for c in ("crop1", "crop2")}
    calls = []
    real = suite_mod.suite_rows
    monkeypatch.setattr(suite_mod, "suite_rows",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    err = _log(capsys, cfg)
    assert "2 for Metric 8 alone" in err
    assert calls == []
    assert {c: store.read_crop_suite(c) for c in suite_before} == suite_before


@pytest.mark.parametrize("killed_at", ["write_arrays", "write_crop_suite"])
def test_a_crop_interrupted_while_its_results_are_written_is_not_published(project, capsys,
                                                                           monkeypatch,
                                                                           killed_at):
    """Module docstring: arrays first, the row last, so an interrupted
    build leaves every crop complete or stale, never half-recorded; and (record_crop) 'until its
    new row is written the crop is simply absent ... an interruption never pairs new meshes with
    an old row'. Killed before its arrays or after them (before its row), the crop re-analysed
    has no row in the store, and the next build analyses it again and leaves a consistent
    store."""
    root, cfg = project
    store = Store(root / "results")
    real = getattr(Store, killed_at)

    def killed(self, crop, *args, **kwargs):
        if crop == "crop1" and self.root == store.root:
            raise KeyboardInterrupt
        return real(self, crop, *args, **kwargs)

    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    monkeypatch.setattr(Store, killed_at, killed)
    _log(capsys, cfg, "--crop", "crop1", status=130)
    monkeypatch.setattr(Store, killed_at, real)
    assert "crop1" not in set(store.read_per_crop()["crop"])
    assert "crop1" not in store.read_manifest()["crops"]
    assert "analysis: 2 stale crop(s), 0 fresh" in _log(capsys, cfg)
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert check(load_config(cfg)) == []


@pytest.mark.parametrize("killed_after", ["update_manifest", "upsert_per_crop"])
def test_a_crop_interrupted_after_its_entry_or_its_row_is_absent_or_whole(project, capsys,
                                                                         monkeypatch,
                                                                         killed_after):
    """record_crop: 'its row is never without its entry'. Killed just after its new manifest
    entry is written, the crop has no row, so neither a render nor check takes it for an
    imported one (a row without an entry once did: a Ctrl-C between the two writes, and the
    next --render-only published the new row as 'imported'); the next build analyses it
    again. Killed just after its row, the record is whole, and the next build, which finds it
    fresh, leaves the earlier record's copy aside no more."""
    root, cfg = project
    store = Store(root / "results")
    real = getattr(Store, killed_after)

    def then_killed(self, *args, **kwargs):
        out = real(self, *args, **kwargs)
        frame = args[0] if args else None
        about_crop1 = (kwargs.get("crop") == "crop1" if killed_after == "update_manifest"
                       else frame is not None and "crop1" in set(frame["crop"]))
        if about_crop1 and self.root == store.root:
            raise KeyboardInterrupt
        return out

    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    monkeypatch.setattr(Store, killed_after, then_killed)
    _log(capsys, cfg, "--crop", "crop1", status=130)
    monkeypatch.setattr(Store, killed_after, real)
    rows = set(store.read_per_crop()["crop"])
    entries = set(store.read_manifest()["crops"])
    assert rows <= entries, (rows, entries)   # no row without its entry
    if killed_after == "update_manifest":
        assert "crop1" not in rows and "crop1" in entries
        assert not [p for p in check(load_config(cfg)) if "imported" in p]
        assert "analysis: 2 stale crop(s), 0 fresh" in _log(capsys, cfg)
    else:
        assert "crop1" in rows and "crop1" in store.set_aside.crops_held()
        assert "analysis: 1 stale crop(s), 1 fresh" in _log(capsys, cfg)
        assert "crop1" not in store.set_aside.crops_held()
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert check(load_config(cfg)) == []


def test_a_paper_is_not_written_from_tables_older_than_the_rows(project, capsys, monkeypatch):
    """Store.tables_out_of_date: a build interrupted after it recorded a re-analysed crop and
    before it aggregated (a reviewer's Ctrl-C) left the old tables beside the new row, and
    `sitegen paper` then wrote a per-crop table of the new value under summaries of the old
    one, without a word, and check found nothing (site and paper each agreed with the store's
    tables). Now paper refuses, naming the file that changed and the remedy, check says it,
    and a render-only build mends both."""
    from sitegen.cli import main

    root, cfg = project
    store = Store(root / "results")
    assert store.tables_out_of_date() == []
    before = store.read_table("overall")

    def interrupted(_store):
        raise KeyboardInterrupt

    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    monkeypatch.setattr(build_mod, "aggregate", interrupted)
    _log(capsys, cfg, "--crop", "crop1", status=130)
    monkeypatch.undo()
    changed = store.tables_out_of_date()
    assert changed[0] == "membrane_topology_per_crop.csv", changed
    suite = changed[1:]   # the crop's suite rows were recomputed too
    assert all(f.startswith("suite/") for f in suite), changed
    pd.testing.assert_frame_equal(store.read_table("overall"), before)   # the old tables
    capsys.readouterr()
    assert main(["paper", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert ("its aggregate tables were computed before membrane_topology_per_crop.csv"
            + (f" and {len(suite)} suite/ table(s)" if suite else "") + " last changed") in err and "`sitegen build --render-only` computes them again" in err, err
    assert [p for p in check(load_config(cfg)) if "were computed before" in p]
    assert main(["build", "--config", str(cfg), "--render-only"]) == 0
    assert store.tables_out_of_date() == []
    assert main(["paper", "--config", str(cfg)]) == 0


def test_a_suite_run_interrupted_before_its_record_is_not_taken_for_the_old_one(
        project, capsys, monkeypatch):
    """recording.record_suite: the entry stops vouching for the suite's rows before they change, so an
    interruption between the two writes leaves the rows stale (run again next time), never
    mislabelled. Interrupted just after the new rows ([suite] edited) are written, then built
    with the old [suite] again: the rows of the edited parameters must not pass for those of
    the old ones; the suite runs again and the old rows come back."""
    root, cfg = project
    store = Store(root / "results")
    base = cfg.read_text()
    original = store.read_crop_suite("crop1")
    real = Store.write_crop_suite

    def then_killed(self, crop, rows):
        out = real(self, crop, rows)
        if crop == "crop1" and rows:
            raise KeyboardInterrupt
        return out

    cfg.write_text(base + "[suite]\nnarrow_width_nm = 50.0\n")
    monkeypatch.setattr(Store, "write_crop_suite", then_killed)
    _log(capsys, cfg, "--crop", "crop1", status=130)
    monkeypatch.setattr(Store, "write_crop_suite", real)
    assert store.read_crop_suite("crop1") != original   # the edited parameters' rows
    cfg.write_text(base)
    err = _log(capsys, cfg)
    assert "1 stale crop(s), 1 fresh; 1 for the wider suite alone" in err
    assert store.read_crop_suite("crop1") == original
    assert check(load_config(cfg)) == []


@pytest.mark.parametrize("edit", ["", "[suite]\nnarrow_width_nm = 50.0\n"])
def test_a_build_interrupted_before_its_aggregation_leaves_each_crops_suite_rows(
        project, capsys, monkeypatch, edit):
    """A build interrupted after its crops are recorded but before the aggregation that
    collects the suite's tables (Ctrl-C, a kill) leaves each recorded crop's rows of the wider
    suite in suite/, as its per-crop row is: they were missing (set aside with the crop's old
    record), so the store's suite tables lacked the crops its per-crop table and manifest
    held, and check listed every suite number of their pages as one the store did not have.
    Both ways a crop is recorded: analysed whole (--force), and the suite alone ([suite]
    edited)."""
    root, cfg = project
    store = Store(root / "results")
    cfg.write_text(cfg.read_text() + edit)

    def interrupted(_store):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_mod, "aggregate", interrupted)
    _log(capsys, cfg, *([] if edit else ["--force"]), status=130)
    names = store.list_suite()
    assert names
    for name in names:
        table = store.read_suite(name).set_index("crop")
        assert sorted(table.index) == ["crop1", "crop2"], name
        for crop in ("crop1", "crop2"):
            own = store.read_crop_suite(crop)[name]
            for k, v in own.items():   # a value the crop has none of (None) reads back as NaN
                got = table.at[crop, k]
                assert (pd.isna(got) if v is None else got == pytest.approx(v)), (name, crop, k)
            assert table.at[crop, "prep"] == store.read_per_crop().set_index("crop").at[crop, "prep"]
    assert not [p for p in check(load_config(cfg)) if "has no such value" in p]


def test_a_first_build_interrupted_before_its_aggregation_writes_tables_as_collect_does(
        tmp_path, monkeypatch):
    """The suite rows a recorded crop puts into suite/ (a build interrupted before its
    aggregation, on a store with no suite tables yet) are in collect_suite's column order and
    carry the crop's region group; the next build writes the tables byte for byte the same."""
    from sitegen.schema import SUITE_COLUMNS
    from test_build import _build, _project

    rows = [f"crop1,ph-1,Liver,Chemical,Lobule,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,Lobule,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)

    def interrupted(_store):
        raise KeyboardInterrupt

    monkeypatch.setattr(build_mod, "aggregate", interrupted)
    assert _build(cfg) == 130
    store = Store(tmp_path / "results")
    text = {n: store.suite_path(n).read_text() for n in store.list_suite()}
    assert text
    for name in text:
        table = store.read_suite(name)
        assert list(table["region_group"]) == ["Lobule", "Lobule"], name
        order = [c for c in SUITE_COLUMNS[name] if c in table.columns]
        assert list(table.columns[:len(order)]) == order, name
    monkeypatch.undo()
    assert _build(cfg) == 0
    assert {n: store.suite_path(n).read_text() for n in store.list_suite()} == text


def test_the_em_volume_is_looked_up_for_bucket_crops_alone_and_a_failure_is_a_note(
        tmp_path, monkeypatch):
    """_em_array: a crop of the CellMap bucket gets its dataset's EM volume looked up
    (sitegen.remote.em_array, tested against an S3 stand-in in test_remote), with the build's
    read timeout; a phantom or a crop elsewhere is not looked up (its link has no EM layer); a
    lookup that fails leaves the volume unrecorded, with a note for the log."""
    from sitegen.catalog import load_catalog

    bucket = ("s3://janelia-cosem-datasets/jrc_mus-liver-3/jrc_mus-liver-3.zarr/recon-1/labels/"
              "groundtruth/crop1")
    rows = [f"crop1,jrc_mus-liver-3,Liver,Chemical,,a,{bucket}\n",
            "crop2,ph-1,Liver,Chemical,,a,http://127.0.0.1:9/ph-1/ph-1.zarr/recon-1/labels/"
            "groundtruth/crop2\n",
            f"crop3,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=96)}\n"]
    from test_build import _project

    cfg = _project(tmp_path, rows)
    config = load_config(cfg)
    catalog = load_catalog(config.path("catalog"))
    calls = []

    def looked_up(url, *, timeout_s):
        calls.append((url, timeout_s))
        return "recon-1/em/fibsem-uint16"

    monkeypatch.setattr(build_mod, "em_array", looked_up)
    found = {e.crop: build_mod._em_array(catalog, e, config) for e in catalog}
    assert found == {"crop1": ("recon-1/em/fibsem-uint16", []), "crop2": (None, []),
                     "crop3": (None, [])}
    assert calls == [(bucket, config.data.read_timeout_s)]

    def unreachable(url, *, timeout_s):
        raise OSError("connection refused")

    monkeypatch.setattr(build_mod, "em_array", unreachable)
    em, notes = build_mod._em_array(catalog, catalog.entries[0], config)
    assert em is None and notes == ["its dataset's EM volume could not be looked up (OSError: "
                                    "connection refused); the Neuroglancer link names the "
                                    "8-bit one"]


def test_force_on_a_stale_crop_that_fails_sets_its_results_aside(project, capsys):
    """recording.forget_failed: earlier results are kept after a failure only when they still match the
    crop's source, parameters and code (a --force re-run of a fresh crop). A crop that is stale
    (its source moved) and fails under --force must not be published with its old results:
    they are set aside, as without --force."""
    root, cfg = project
    store = Store(root / "results")
    (root / "crops.csv").write_text(
        HEADER + ROWS[0] + f"crop2,ph-1,Liver,Rapid HPF,,b,{root}/gone/crop2\n")
    err = _log(capsys, cfg, "--force", "--crop", "crop2", status=1)
    assert "crop2: FAILED:" in err
    assert "crop2: keeps its earlier results" not in err
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
    assert list(store.set_aside.read_per_crop()["crop"]) == ["crop2"]


def test_a_crop_whose_row_is_gone_is_analysed_again(project, capsys):
    """Module docstring: a crop is fresh only when its manifest entry matches *and its row* and
    arrays are in the store. A crop whose row alone was lost (its entry and files intact) is
    stale, analysed again, and its row comes back."""
    root, cfg = project
    store = Store(root / "results")
    rows = store.read_per_crop()
    store.write_per_crop(rows[rows["crop"] != "crop2"].reset_index(drop=True))
    err = _log(capsys, cfg)
    assert "analysis: 1 stale crop(s), 1 fresh" in err
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert check(load_config(cfg)) == []


def test_the_fingerprint_covers_the_classes_and_level_read_and_the_phantom_generator(
        project, monkeypatch):
    """The fingerprint holds the source identity: the ECS classes and the scale level read
    (module docstring, source_identity), and for a phantom its generator's code ('a change to
    the generator is a change of the input'). Each changes both fingerprints."""
    import dataclasses

    import sitegen.phantoms.layout as layout

    _, cfg = project
    config = load_config(cfg)
    entry = config.load_catalog()["crop1"]

    def fps(c):
        return (freshness.crop_fingerprint(entry, c, "v"),
                freshness.suite_fingerprint(entry, c, "v"))

    base = fps(config)
    for change in ({"ecs_classes": ("ecs", "bm")}, {"scale": "s1"}):
        other = dataclasses.replace(config, data=dataclasses.replace(config.data, **change))
        now = fps(other)
        assert now[0] != base[0] and now[1] != base[1], change
    monkeypatch.setattr(layout, "generator_hash", lambda: "f" * 12)
    now = fps(config)
    assert now[0] != base[0] and now[1] != base[1]


def test_force_analyses_both_halves_of_a_crop_whose_suite_alone_is_stale(project, capsys):
    """README/log: '--force: every asked-for crop is analysed again': after a [suite] edit
    (which alone would run the suite only), --force runs Metric 8 too: the crop's mesh is
    written anew, and the log gives no crop as run for one half alone."""
    root, cfg = project
    store = Store(root / "results")
    mesh = store.crop_file("crop1", "mesh.npz").stat().st_mtime_ns
    cfg.write_text(cfg.read_text() + "[suite]\nnarrow_width_nm = 50.0\n")
    err = _log(capsys, cfg, "--force", "--crop", "crop1")
    assert "analysis: 1 stale crop(s), 0 fresh (of the 1 asked for)\n" in err
    assert "alone" not in err
    assert store.crop_file("crop1", "mesh.npz").stat().st_mtime_ns != mesh


def test_a_build_with_nothing_changed_does_not_rewrite_the_per_crop_table(project):
    """sync_with_catalog: 'A table is rewritten only when something changed': with the same
    catalog, the per-crop table is left as it is (the same file)."""
    root, cfg = project
    store = Store(root / "results")
    before = store.per_crop_path.stat()
    config = load_config(cfg)
    assert recording.sync_with_catalog(store, config.load_catalog()) == []
    after = store.per_crop_path.stat()
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)


def test_an_error_while_storing_one_crop_fails_that_crop_only(tmp_path, capsys, monkeypatch):
    """README: a crop that cannot be read or analysed is named with its reason and skipped; the
    others go on, and the exit status says that one failed. The same holds for a crop whose
    results cannot be written to the store: it is named, with the store's error, the others
    are published, and the build exits 1."""
    from sitegen.errors import StoreError

    cfg = _project(tmp_path, ROWS)
    real = Store.write_bytes

    def refuse(self, crop, name, data):
        if crop == "crop2":
            raise StoreError(f"{crop}/{name}: the disk refused it")
        return real(self, crop, name, data)

    monkeypatch.setattr(Store, "write_bytes", refuse)
    err = _log(capsys, cfg, status=1)
    assert "crop2: FAILED while storing: crop2/" in err and "the disk refused it" in err
    assert "1 of 2 crops failed: crop2" in err
    assert list(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1"]
    assert (tmp_path / "site" / "index.html").is_file()


def _written_crop(tmp_path):
    from sitegen.phantoms import make, write_crop

    ball = make("sphere", radius_nm=96, margin_nm=32, voxel_nm=16)
    return Path(write_crop(ball, tmp_path / "data", dataset="ph-1", crop="crop1"))


def test_a_source_written_with_dot_dot_for_the_same_folder_keeps_its_results(tmp_path, capsys):
    """README: a local source written another way for the same folder is the same source, its
    results kept. An absolute path through '..' (data/../data/crop1) names the folder that
    data/crop1 names."""
    path = _written_crop(tmp_path)
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{path}\n"])
    assert _build(cfg) == 0
    detour = path.parent / ".." / path.parent.name / path.name
    assert detour.is_dir() and str(detour) != str(path)
    _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{detour}\n"])
    err = _log(capsys, cfg)
    assert "analysis: 0 stale crop(s), 1 fresh" in err
    assert "1 crop(s) name the folder they named before, written another way" in err


def test_a_source_rewritten_together_with_a_parameter_is_still_analysed_again(tmp_path,
                                                                             capsys):
    """Only the writing of the source is forgiven (same_folder_rewritten: 'only what else
    changed (parameters, code, the data themselves) can make it stale'): a relative path made
    absolute in the same edit as a parameter change leaves the crop stale for the parameter."""
    path = _written_crop(tmp_path)
    relative = path.relative_to(tmp_path).as_posix()
    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{relative}\n"])
    assert _build(cfg) == 0
    store = Store(tmp_path / "results")
    before = store.read_per_crop().loc[0, "abs_deviation_p50_nm"]
    _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{path}\n"])
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    err = _log(capsys, cfg)
    assert "analysis: 1 stale crop(s), 0 fresh" in err
    assert "analysis.protrusion_sigma_nm 60.0 -> 40.0: 1 crop(s) (crop1)" in err
    assert store.read_per_crop().loc[0, "abs_deviation_p50_nm"] != before
    assert check(load_config(cfg)) == []


def test_a_failed_crop_taken_back_by_a_build_is_no_longer_held_back(project, capsys):
    """FAILED_ASIDE holds a crop back from builds that do not analyse it only until a build
    that analyses it takes it back (sync_with_catalog: 'the mark is spent'). After that it is a
    crop like any other: set aside by a narrower catalog, it comes back with --render-only."""
    root, cfg = project
    store = Store(root / "results")
    catalog = root / "crops.csv"
    catalog.write_text(HEADER + ROWS[0] + f"crop2,ph-1,Liver,Rapid HPF,,b,{root}/gone/crop2\n")
    _log(capsys, cfg, status=1)
    assert list(store.set_aside.read_per_crop()["crop"]) == ["crop2"]
    catalog.write_text(HEADER + "".join(ROWS))
    assert "analysis: 0 stale crop(s), 2 fresh" in _log(capsys, cfg)
    catalog.write_text(HEADER + ROWS[0])
    _log(capsys, cfg, "--render-only")
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
    catalog.write_text(HEADER + "".join(ROWS))
    err = _log(capsys, cfg, "--render-only")
    assert "brought back from" in err and "stay set aside" not in err
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]


def test_a_crop_whose_metric8_alone_run_fails_is_not_published_with_its_old_results(
        project, capsys, monkeypatch):
    """An [analysis] edit the suite does not use runs Metric 8 alone; when that run fails for a
    crop, its Metric 8 results (of the old parameters) no longer match and must leave the site
    and the paper, set aside (README: 'Its earlier results, if they no longer match, leave the
    site and the paper but are set aside'); only a failed *suite-alone* run keeps them."""
    import sitegen.analysis
    from sitegen.errors import AnalysisError

    root, cfg = project
    store = Store(root / "results")
    real = sitegen.analysis.analyze_crop

    def fails_on_crop2(cells, *args, **kwargs):
        if cells.shape == (20, 20, 20):      # the 128 nm ball of crop2
            raise AnalysisError("no membrane here")
        return real(cells, *args, **kwargs)

    monkeypatch.setattr(sitegen.analysis, "analyze_crop", fails_on_crop2)
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 40.0\n")
    err = _log(capsys, cfg, status=1)
    assert "2 for Metric 8 alone" in err and "crop2: FAILED: no membrane here" in err
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
    assert list(store.set_aside.read_per_crop()["crop"]) == ["crop2"]
