"""A crop whose results cannot be written: named and skipped, its earlier results not lost.

The store's own writes can fail for one crop (a full disk, a folder it may not write, a file where
the crop's folder should be). Such a crop fails as a crop whose analysis failed does: the others
are stored and rendered, the exit status says one failed, and the crop's earlier results are kept
when they still match, or else set aside, never deleted.
"""

from __future__ import annotations

import pytest

from sitegen.recording import failed_aside
from sitegen.cli import EXIT_INTERRUPTED, main
from sitegen.errors import StoreError
from sitegen.store import Store

CATALOG = """crop,dataset,tissue,prep,region_group,anatomy,source
crop1,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96&margin_nm=32&voxel_nm=16
crop2,ph-1,Liver,Rapid HPF,,b,phantom:sphere?radius_nm=128&margin_nm=32&voxel_nm=16
"""


@pytest.fixture
def project(tmp_path, monkeypatch):
    (tmp_path / "crops.csv").write_text(CATALOG)
    (tmp_path / "sitegen.toml").write_text('[paths]\ncatalog = "crops.csv"\n'
                                           'phantom_cache = "cache"\n')
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _build(*args):
    return main(["build", "--config", "sitegen.toml", *args])


def test_a_crop_whose_folder_cannot_be_made_fails_alone(project, capsys):
    """A file where crops/crop2/ should be: an OSError of the store's own write. crop2 is named
    as failed while storing; crop1 is stored and the site rendered; the exit status is 1."""
    (project / "results" / "crops").mkdir(parents=True)
    (project / "results" / "crops" / "crop2").write_text("in the way")
    assert _build() == 1
    out = capsys.readouterr().err
    assert "crop2: FAILED while storing:" in out and "File exists" in out
    store = Store(project / "results")
    assert sorted(store.read_per_crop()["crop"]) == ["crop1"]
    assert (project / "site" / "index.html").is_file()


@pytest.fixture
def refusing(monkeypatch):
    """Store.write_bytes refuses crop2's files in the published store (not in set_aside/)."""
    real = Store.write_bytes

    def refuse(self, crop, name, data):
        if crop == "crop2" and self.root.name == "results":
            raise StoreError(f"{crop}/{name}: refused")
        return real(self, crop, name, data)

    def arm():
        monkeypatch.setattr(Store, "write_bytes", refuse)
    return arm


def test_earlier_results_that_still_match_are_kept_when_a_forced_rerun_cannot_store(
        project, refusing, capsys):
    """--force re-runs crop2 with the same inputs; its new record cannot be written: the earlier
    record, which still matches, is kept whole (row, manifest entry, folder), and no half-written
    record or set-aside copy is left."""
    assert _build() == 0
    store = Store(project / "results")
    entry = store.read_manifest()["crops"]["crop2"]
    files = sorted(p.name for p in store.crop_dir("crop2").iterdir())
    refusing()
    assert _build("--force", "--crop", "crop2") == 1
    assert "crop2: keeps its earlier results" in capsys.readouterr().err
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert store.read_manifest()["crops"]["crop2"] == entry
    assert sorted(p.name for p in store.crop_dir("crop2").iterdir()) == files
    assert store.set_aside.crops_held() == set()


def test_earlier_results_that_no_longer_match_are_set_aside_when_the_new_cannot_be_stored(
        project, refusing, capsys):
    """A parameter changed, so crop2 is stale and re-analysed; its new record cannot be written:
    the earlier record leaves the published store and waits, whole, in set_aside/ (marked as
    after a failure), as after a failed analysis; the next build that stores it takes it up."""
    assert _build() == 0
    store = Store(project / "results")
    (project / "sitegen.toml").write_text('[paths]\ncatalog = "crops.csv"\n'
                                          'phantom_cache = "cache"\n'
                                          '[analysis]\nbbox_pad_vox = 5\n')
    refusing()
    assert _build("--crop", "crop2") == 1
    assert "crop2: its earlier results no longer match and stay set aside" in \
        capsys.readouterr().err
    assert "crop2" not in set(store.read_per_crop()["crop"])
    assert not store.crop_dir("crop2").exists()
    assert store.set_aside.crops_with_rows() == {"crop2"} and failed_aside(store) == {"crop2"}
    assert store.set_aside.crop_dir("crop2").is_dir()


def test_a_set_aside_record_survives_an_interrupted_replacement(project, monkeypatch):
    """An interruption after the old record was set aside and part of the new one written leaves
    a folder without a row in the store. The next build that analyses the crop brings the whole
    old record back (not the partial folder with the old row), finds it fresh, and publishes it
    with its own files."""
    assert _build() == 0
    store = Store(project / "results")
    files = sorted(p.name for p in store.crop_dir("crop2").iterdir())
    from sitegen import recording

    def interrupted(store_, config, done, fingerprints, versions, order=None):
        recording.set_aside_for_replacement(store_, done.entry.crop)
        store_.write_bytes(done.entry.crop, "partial.bin", b"cut short")
        raise KeyboardInterrupt

    with monkeypatch.context() as patched:
        patched.setattr(recording, "record_crop", interrupted)
        assert _build("--force", "--crop", "crop2") == EXIT_INTERRUPTED
    assert "crop2" not in set(store.read_per_crop()["crop"])
    assert _build() == 0
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert sorted(p.name for p in store.crop_dir("crop2").iterdir()) == files


def test_earlier_results_stay_whole_when_their_folder_cannot_be_set_aside(project, monkeypatch,
                                                                          capsys):
    """--force on a crop whose folder cannot be moved (a read-only folder: renaming a directory
    needs write access to it and to its parent): setting its record aside fails half-way, after
    its row and entry were copied aside. The crop fails with its earlier record put back whole,
    in the published store, with every file; nothing of it is deleted, none is left aside, and
    the site and paper still agree with the store (a build once left the row aside and the
    folder behind, or emptied the folder while cleaning up a record that was never written)."""
    import os

    from sitegen import store as store_module
    from sitegen.check import check
    from sitegen.config import load_config

    assert _build() == 0
    store = Store(project / "results")
    entry = store.read_manifest()["crops"]["crop2"]
    files = {p.name: p.read_bytes() for p in store.crop_dir("crop2").iterdir()}
    real = os.replace

    def refuse_the_folder(src, dst, *args, **kwargs):
        if os.path.isdir(src) and os.path.basename(src) == "crop2":
            raise PermissionError(13, "Permission denied", str(src))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(store_module.os, "replace", refuse_the_folder)
    assert _build("--force", "--crop", "crop2") == 1
    err = capsys.readouterr().err
    assert ("crop2: FAILED while storing: its earlier results could not be set aside to write "
            "the new ones ([Errno 13] Permission denied: ") in err
    assert "they are kept as they were" in err and "partial record" not in err
    monkeypatch.setattr(store_module.os, "replace", real)
    assert sorted(store.read_per_crop()["crop"]) == ["crop1", "crop2"]
    assert store.read_manifest()["crops"]["crop2"] == entry
    assert {p.name: p.read_bytes() for p in store.crop_dir("crop2").iterdir()} == files
    assert store.set_aside.crops_held() == set()
    assert check(load_config(project / "sitegen.toml")) == []


def test_aggregating_rows_already_aggregated_keeps_the_tables_and_anything_else_recomputes(
        tmp_path, monkeypatch):
    """The tables record the files they were computed from, sitegen's statistics version and
    their own digests: a store whose tables are all three's keeps them untouched (the bootstrap
    intervals take seconds), and each of a changed row, a newer statistics code, a table edited
    by hand and a table removed makes the tables computed afresh, as they were."""
    import hashlib

    from paper_support import study_store
    from sitegen import build

    store = study_store(tmp_path / "results")      # aggregated once
    folder = store.root / "tables"

    def digests():
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.glob("*.csv"))}

    first, times = digests(), {p.name: p.stat().st_mtime_ns for p in folder.glob("*.csv")}
    assert len(first) == 10     # Metric 8's seven and the suite's three
    again = build.aggregate(store)
    assert again.recomputed is False and again.n_ungrouped == 12
    assert digests() == first
    assert {p.name: p.stat().st_mtime_ns for p in folder.glob("*.csv")} == times

    # A table edited by hand, or removed: computed again, and as it was.
    overall = folder / "overall.csv"
    overall.write_text(overall.read_text().replace("Liver", "Livre"))
    assert build.aggregate(store).recomputed is True and digests() == first
    (folder / "effect_sizes.csv").unlink()
    assert build.aggregate(store).recomputed is True and digests() == first
    # Another statistics code: computed again.
    monkeypatch.setattr(build, "statistics_version", lambda: "another version")
    assert build.aggregate(store).recomputed is True and digests() == first
    assert build.aggregate(store).recomputed is False
    monkeypatch.undo()
    # Rows changed (every Liver Chemical gap 100 nm wider, so its median is): computed again.
    rows = store.read_per_crop()
    rows.loc[(rows["tissue"] == "Liver") & (rows["prep"] == "Chemical"), "gap_p50_nm"] += 100.0
    store.write_per_crop(rows)
    assert build.aggregate(store).recomputed is True
    assert digests() != first and digests()["overall.csv"] != first["overall.csv"]
