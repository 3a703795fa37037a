"""The command line: help for every verb, config errors as one line, and a build that reads crops."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sitegen.cli import main
from sitegen.store import Store

ROOT = Path(__file__).resolve().parents[1]
VERBS = ["build", "paper", "serve", "check", "measure", "new"]
#: The path overrides each verb takes (measure reads no catalog and writes no site or paper;
#: new writes a configuration, and reads none).
PATH_OPTIONS = {"measure": ("--config", "--results"), "paper": ("--config", "--results", "--paper"),
                "new": ()}


def _run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "sitegen.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_top_level_help():
    out = _run("--help")
    assert out.returncode == 0
    for verb in VERBS:
        assert verb in out.stdout


@pytest.mark.parametrize("verb", VERBS)
def test_verb_help(verb):
    out = _run(verb, "--help")
    assert out.returncode == 0
    assert f"usage: sitegen {verb}" in out.stdout
    expected = PATH_OPTIONS.get(verb, ("--config", "--catalog", "--results", "--site", "--paper"))
    for option in ("--config", "--catalog", "--results", "--site", "--paper"):
        assert (option in out.stdout) == (option in expected), option


def test_bad_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[analysis]\nsigma = 3\n")
    assert main(["build", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"sitegen build: error: {cfg}: unknown key 'analysis.sigma' "
                             "(known keys of [analysis]: working_voxel_nm, ")


def test_build_reads_a_catalog_and_reports_a_bad_crop(tmp_path, capsys):
    catalog = tmp_path / "crops.csv"
    catalog.write_text(
        "crop,dataset,tissue,prep,region_group,anatomy,source\n"
        "crop1,ph-1,Liver,Chemical,,ball,phantom:sphere?radius_nm=96&margin_nm=32&voxel_nm=16\n"
        f"crop2,ph-1,Liver,Rapid HPF,,missing,{tmp_path}/nowhere/crop2\n"
    )
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nphantom_cache = "cache"\n')
    status = main(["build", "--config", str(cfg), "--catalog", str(catalog)])
    err = capsys.readouterr().err
    # The bad crop is named and skipped; the good one still goes all the way through, and the
    # non-zero exit says that not every crop made it.
    assert status == 1
    assert "crop2: FAILED:" in err and "no such crop" in err
    assert (tmp_path / "cache" / "ph-1" / "ph-1.zarr" / "recon-1" / "labels" / "groundtruth"
            / "crop1").is_dir()
    store = Store(tmp_path / "results")
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
    assert set(store.read_manifest()["crops"]) == {"crop1"}
    assert (tmp_path / "site" / "index.html").is_file()
    # Every cell's surface is kept for the Neuroglancer view (the sphere phantom has one cell).
    cells = store.read_arrays("crop1", name="cells")
    assert sorted(cells) == ["faces_1", "vertices_1"]
    # The store keeps each channel's GLB; the site serves the same bytes.
    for channel in ("curvature", "protrusion", "gap"):
        stored = store.read_bytes("crop1", f"{channel}.glb")
        assert stored[:4] == b"glTF"
        assert stored == (tmp_path / "site" / "gallery" / "crop1" / f"{channel}.glb").read_bytes()
    assert (tmp_path / "paper" / "generated" / "numbers.tex").is_file()


def test_unknown_crop_filter(tmp_path, capsys):
    catalog = tmp_path / "crops.csv"
    catalog.write_text("crop,dataset,tissue,prep,region_group,anatomy,source\n"
                       "crop1,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96&voxel_nm=16\n")
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\ncatalog = "crops.csv"\n')
    assert main(["build", "--config", str(cfg), "--crop", "crop77"]) == 2
    err = capsys.readouterr().err
    assert f"--crop names crop(s) not in {catalog}: crop77" in err
    assert "did you mean" not in err  # crop77 is not a slip of crop1
    assert not (tmp_path / "results").exists()  # refused before any work


@pytest.mark.parametrize("typed", ["1033", "Crop1033", "crop1303", "crop103"])
def test_a_mistyped_crop_filter_names_the_crop_meant(tmp_path, capsys, typed):
    catalog = tmp_path / "crops.csv"
    catalog.write_text("crop,dataset,tissue,prep,region_group,anatomy,source\n"
                       "crop1033,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96&voxel_nm=16\n"
                       "crop2,ph-1,Liver,Chemical,,a,phantom:sphere?radius_nm=96&voxel_nm=16\n")
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\ncatalog = "crops.csv"\n')
    assert main(["build", "--config", str(cfg), "--crop", typed]) == 2
    err = capsys.readouterr().err
    assert f"--crop names crop(s) not in {catalog}: {typed} (did you mean crop1033?)" in err
    assert not (tmp_path / "results").exists()


def test_an_unexpected_error_in_one_crop_does_not_stop_the_others(tmp_path, capsys, monkeypatch):
    import sitegen.analysis

    real = sitegen.analysis.analyze_crop

    def flaky(cells, *args, **kwargs):
        if cells.shape == (20, 20, 20):  # the 128 nm ball of crop2
            raise ZeroDivisionError("boom")
        return real(cells, *args, **kwargs)

    monkeypatch.setattr(sitegen.analysis, "analyze_crop", flaky)
    catalog = tmp_path / "crops.csv"
    catalog.write_text(
        "crop,dataset,tissue,prep,region_group,anatomy,source\n"
        "crop1,ph-1,Liver,Chemical,,ball,phantom:sphere?radius_nm=96&margin_nm=32&voxel_nm=16\n"
        "crop2,ph-1,Liver,Rapid HPF,,ball,phantom:sphere?radius_nm=128&margin_nm=32&voxel_nm=16\n"
    )
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nphantom_cache = "cache"\n')
    assert main(["build", "--config", str(cfg), "--catalog", str(catalog)]) == 1
    err = capsys.readouterr().err
    assert "crop2: FAILED: unexpected ZeroDivisionError: boom (a sitegen bug" in err
    assert list(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1"]


def test_serve_on_a_busy_port_fails_before_any_build(tmp_path, capsys, monkeypatch):
    import socket

    from sitegen import build as build_mod

    def no_build(*args, **kwargs):
        raise AssertionError("the build ran before the port was checked")

    monkeypatch.setattr(build_mod, "build", no_build)
    (tmp_path / "sitegen.toml").write_text("")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert main(["serve", "--config", str(tmp_path / "sitegen.toml"), "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"--port {port}: cannot serve on 127.0.0.1:{port}" in err


@pytest.mark.parametrize("value", ["0", "-3"])
def test_workers_must_be_positive(value, capsys):
    with pytest.raises(SystemExit):
        main(["build", "--workers", value])
    assert f"argument --workers: must be 1 or more, got {int(value)}" in capsys.readouterr().err


def test_python_dash_m_runs_the_command_line():
    out = subprocess.run([sys.executable, "-m", "sitegen", "--help"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("usage: sitegen")


def _imported_study_project(tmp_path):
    """A project in ``tmp_path`` whose store holds the study's published per-crop table alone
    (no crop computed), with the study's catalog: (its results folder, its sitegen.toml)."""
    import shutil

    results = tmp_path / "results"
    results.mkdir()
    shutil.copyfile(ROOT / "study" / "results" / "membrane_topology_per_crop.csv",
                    results / "membrane_topology_per_crop.csv")
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(f'[paths]\ncatalog = "{ROOT / "content" / "crops_study.csv"}"\n'
                   f'results = "results"\nsite = "site"\npaper = "paper"\n'
                   '[data]\necs_classes = ["ecs", "bm"]\n')
    return results, cfg


def test_measure_writes_the_method_figures_into_a_render_only_store(tmp_path, capsys):
    """`sitegen measure` gives a store that is only ever rendered (here the study's published
    table, no crop computed) the Methods figures a build would measure, keyed to the parameters
    and the analysis code; it measures again only when the parameters change, and the rendered
    Methods page then quotes the figures instead of saying that none are held."""
    import json

    from sitegen.analysis.calibration import measurement_figures
    from sitegen.analysis.params import Params
    from sitegen.freshness import code_version

    results, cfg = _imported_study_project(tmp_path)

    # Before: the page says that the store holds none, and how to get them.
    assert main(["build", "--config", str(cfg), "--render-only"]) == 0
    methods = " ".join((tmp_path / "site" / "methods.html").read_text().split())
    assert "this store holds no measurement figures yet" in methods
    # The ECS classes are the configuration's, and Methods says what the study's choice means.
    assert ('<span data-ecs-classes="ecs,bm"><code>ecs</code> and <code>bm</code></span> label '
            'arrays') in methods
    assert "basement membrane counts as ECS where it is annotated" in methods
    assert "<code>sitegen measure</code> for a store that is only rendered" in methods

    assert main(["measure", "--config", str(cfg)]) == 0
    assert "measurements: written to" in capsys.readouterr().err
    entry = json.loads((results / "manifest.json").read_text())["store"]["measurements"]
    assert entry["code_version"] == code_version()
    assert entry["params"]["protrusion_sigma_nm"] == Params().protrusion_sigma_nm
    figures = entry["figures"]
    # The figures are the calibration's at these parameters, and they are the measured kind the
    # calibration tests check against analytic answers (a published count of about 12 smooths
    # as sigma 25-30 nm; the 50 nm cylinder reads too curved).
    expected = measurement_figures(Params())
    for key in ("protrusion_sigma_eff_published_nm", "cylinder_curvature_bias",
                "flat_tilted_abs_curvature_p50_nm-1"):
        assert figures[key] == pytest.approx(expected[key], rel=1e-12)
    assert 25.0 <= figures["protrusion_sigma_eff_published_nm"] <= 30.0

    assert main(["measure", "--config", str(cfg)]) == 0
    assert "already holds them" in capsys.readouterr().err

    # Other parameters: measured again, for them.
    cfg.write_text(cfg.read_text() + "[analysis]\nprotrusion_sigma_nm = 45.0\n")
    assert main(["measure", "--config", str(cfg)]) == 0
    assert "measurements: written to" in capsys.readouterr().err
    entry = json.loads((results / "manifest.json").read_text())["store"]["measurements"]
    assert entry["params"]["protrusion_sigma_nm"] == 45.0
    assert entry["figures"]["sigma_d_nm"] == 45.0

    assert main(["build", "--config", str(cfg), "--render-only"]) == 0
    methods = " ".join((tmp_path / "site" / "methods.html").read_text().split())
    assert "holds no measurement figures" not in methods
    assert "measured on test surfaces at this build's parameters" in methods
    assert main(["check", "--config", str(cfg)]) == 0


def test_options_that_would_do_nothing_are_refused(tmp_path, capsys):
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    assert main(["build", "--config", str(cfg), "--render-only", "--force"]) == 2
    assert "--render-only analyses no crop, so --crop, --force, --workers and --scheduler would" in \
        capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["paper", "--config", str(cfg), "--catalog", "x.csv"])
    err = capsys.readouterr().err
    assert "unrecognized arguments: --catalog" in err
    # The verb's own usage line, which lists the options it does take.
    assert err.startswith("usage: sitegen paper [-h] [--config FILE] [--results DIR] [--paper DIR]")
    assert "sitegen paper: error: unrecognized arguments: --catalog x.csv" in err
    with pytest.raises(SystemExit):
        main(["build", "--workers", "abc"])
    assert "--workers: must be a whole number, got 'abc'" in capsys.readouterr().err


def test_output_folders_that_are_not_theirs_are_refused(tmp_path, capsys):
    """--results that is a file, and a paper folder that is the site, holds the project or holds
    files sitegen did not write: one error each, before any work."""
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["build", "--config", str(cfg), "--results", str(tmp_path / "notes.txt")]) == 2
    assert f"--results {tmp_path / 'notes.txt'}: it is a file, not a results store " \
           "folder" in capsys.readouterr().err
    site = tmp_path / "site"
    assert main(["build", "--config", str(cfg), "--site", str(site), "--paper", str(site)]) == 2
    assert f"--paper {site}: it is the site" in capsys.readouterr().err
    # The store moved onto the default site by --results: the message names the option too.
    assert main(["build", "--config", str(cfg), "--results", str(site)]) == 2
    assert f"it is the results store (--results {site}); choose a folder of its own" in \
        capsys.readouterr().err
    pages = tmp_path / "pages"
    pages.mkdir()
    (pages / "index.md").write_text("mine")
    assert main(["paper", "--config", str(cfg), "--paper", str(pages)]) == 2
    assert "the folder holds files sitegen did not write" in capsys.readouterr().err
    assert (pages / "index.md").read_text() == "mine" and len(list(pages.iterdir())) == 1
    assert main(["paper", "--config", str(cfg), "--paper", str(tmp_path)]) == 2
    assert "it holds the results store" in capsys.readouterr().err


def test_a_refusal_of_the_file_system_names_the_folder_it_is_in_and_what_to_do(tmp_path, capsys):
    """A read-only store, a full disk, a file in the way: one line that names the path, which
    of the project's folders it is in (or on the way to) and the option that moves that folder,
    in words rather than '[Errno 30] Read-only file system'. Root writes through a read-only
    mode, so the errors a read-only mount gives are made here; the file in the way is real."""
    import argparse
    import errno

    from sitegen.cli import os_error_text
    from sitegen.config import load_config

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nresults = "store"\n')
    config = load_config(cfg)
    build = argparse.Namespace(verb="build")
    lock = tmp_path / "store" / ".build.lock"
    assert os_error_text(OSError(errno.EROFS, "Read-only file system", str(lock)), config,
                         build) == (f"{lock}, in the results store {tmp_path / 'store'}: the file "
                                    "system is read-only; make it writable, or choose another "
                                    "with [paths] results")
    # Moved by its option, the option is named.
    moved = config.with_paths(results=str(tmp_path / "other"))
    assert os_error_text(OSError(errno.EROFS, "Read-only file system", str(tmp_path / "other")),
                         moved, build) == (f"the results store {tmp_path / 'other'}: the file "
                                           "system is read-only; make it writable, or choose "
                                           "another with --results")
    stamp = tmp_path / "paper" / "generated" / "sitegen-stamp.json"
    assert os_error_text(OSError(errno.ENOSPC, "No space left on device", str(stamp)), config,
                         build).endswith(": no space left on the device; free some space, or "
                                         "choose another with [paths] paper")
    elsewhere = tmp_path.parent / "elsewhere"
    assert os_error_text(OSError(errno.EACCES, "Permission denied", str(elsewhere)), config,
                         build) == f"{elsewhere}: permission denied; make it writable for this user"
    # Without a path there is nothing to place: the system's words.
    assert os_error_text(OSError(errno.EIO, "Input/output error"), config, build) == (
        "[Errno 5] Input/output error")
    # A file in the way of a new project's folder, for real.
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["new", str(tmp_path / "notes.txt" / "study")]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (f"sitegen new: error: the new project's folder "
                           f"{tmp_path / 'notes.txt' / 'study'}: a part of the path is a file, not "
                           "a folder; check the path")


@pytest.mark.parametrize("verb", ["build", "paper"])
def test_a_paper_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, capsys,
                                                                           monkeypatch, verb):
    """A paper folder on a read-only mount was found out after the analysis, with the site
    already replaced: asked up front, one error names the folder (or the one it would be made
    in) and nothing is analysed or written. os.access stands in for the mount (root writes
    through a read-only mode)."""
    import os

    from sitegen import config as config_mod

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    locked = tmp_path / "paper"
    locked.mkdir()
    real = os.access
    monkeypatch.setattr(config_mod.os, "access",
                        lambda path, mode: False if Path(path) == locked else real(path, mode))
    assert main([verb, "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert (f"[paths] paper = {locked / 'generated'}: this user may not write {locked}, where "
            "it would be made; make it writable, or choose a folder that is") in err, err
    assert not (tmp_path / "results").exists() and not (tmp_path / "site").exists()


@pytest.mark.parametrize("cache", ["phantom_cache", "render_cache"])
def test_a_cache_that_is_a_file_is_refused_before_any_work(tmp_path, capsys, cache):
    """A phantom cache that is a file failed each phantom crop with a FileExistsError (called a
    sitegen bug), and a render cache that is a file was silently not used: one error, up front."""
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(f'[paths]\n{cache} = "notes.txt"\n')
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["build", "--config", str(cfg)]) == 2
    assert f"[paths] {cache} = {tmp_path / 'notes.txt'}: it is a file, not a folder" in \
        capsys.readouterr().err
    assert not (tmp_path / "results").exists()


def test_measure_refuses_a_store_that_is_a_file_or_an_output_folder(tmp_path, capsys):
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["measure", "--config", str(cfg), "--results", str(tmp_path / "notes.txt")]) == 2
    assert "it is a file, not a results store folder" in capsys.readouterr().err
    site = tmp_path / "site"
    cfg.write_text('[paths]\nsite = "site"\n')
    assert main(["measure", "--config", str(cfg), "--results", str(site)]) == 2
    assert f"--results {site}: that is the site or the paper folder" in \
        capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine" and not site.exists()


def test_an_interruption_is_raised_again_only_while_its_verb_runs():
    """sitegen.stop: a signal a library swallowed is raised again by every checkpoint of the
    verb it arrived in, and by none after it (a stale one stopped the next build() called
    in the same process)."""
    import signal

    from sitegen import stop

    def quiet() -> bool:
        # (A KeyboardInterrupt let through would stop pytest itself, not fail this test.)
        try:
            stop.checkpoint()
        except KeyboardInterrupt:
            return False
        return True

    assert quiet()   # nothing received: nothing raised
    with stop.stop_on_signals():
        try:
            signal.raise_signal(signal.SIGTERM)
        except KeyboardInterrupt:   # as trimesh's 'except BaseException' takes it
            pass
        for _ in range(2):
            with pytest.raises(stop.Terminated):
                stop.checkpoint()
    assert quiet()


def test_paper_refuses_a_store_that_is_the_site_folder(tmp_path, capsys):
    """A built site holds tables/*.csv: `paper --results site` read them as a store's and then
    failed on '.../site/membrane_topology_per_crop.csv: file not found'. It is refused as the
    build refuses it, naming both folders, and nothing is written."""
    cfg = tmp_path / "sitegen.toml"
    site = tmp_path / "site"
    (site / "tables").mkdir(parents=True)
    (site / "tables" / "overall.csv").write_text("tissue,prep\n")
    cfg.write_text('[paths]\nsite = "site"\n')
    assert main(["paper", "--config", str(cfg), "--results", str(site)]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        f"sitegen paper: error: [paths] site = {site}: the site folder is replaced as a whole on "
        f"every build, and it is the results store (--results {site}); choose a folder of its "
        "own"]
    assert not (tmp_path / "paper").exists()


def test_a_run_without_a_config_says_which_defaults_it_uses(tmp_path, monkeypatch, capsys):
    """Run outside a project, a verb says first that it uses the defaults, and its error then
    says what is most likely wrong (the folder), not only what the defaults lack; with a
    sitegen.toml there, or --config, the error is the plain one."""
    monkeypatch.chdir(tmp_path)
    hint = (f"no sitegen.toml in {tmp_path}, so this ran on the built-in defaults: run "
            "sitegen in the project's folder, or name its file with --config")
    assert main(["paper"]) == 2
    err = capsys.readouterr().err
    assert f"no sitegen.toml in {tmp_path}: using the built-in defaults" in err
    error = err.rstrip().splitlines()[-1]
    assert error.startswith("sitegen paper: error: ") and error.endswith(f" ({hint})"), error
    # The default catalog missing: said once, without advice about a sitegen.toml there is not.
    assert main(["build"]) == 2
    error = capsys.readouterr().err.rstrip().splitlines()[-1]
    assert "; that is [paths] catalog's default (`sitegen new` starts a project" in error, error
    assert "in sitegen.toml" not in error and error.endswith(f" ({hint})"), error
    # check's one problem here gives that advice itself, and no closing note repeats it ...
    assert main(["check"]) == 1
    said = capsys.readouterr()
    assert f"no sitegen.toml in {tmp_path}: using the built-in defaults" in said.err
    assert (said.out + said.err).count("run sitegen in the project's folder") == 1, said
    # ... while with the defaults' catalog here, its problem is the store's, and the note follows.
    (tmp_path / "content").mkdir()
    shutil.copy(ROOT / "content" / "crops_demo.csv", tmp_path / "content")
    assert main(["check"]) == 1
    said = capsys.readouterr()
    assert "no per-crop table" in said.out and "project's folder" not in said.out, said
    assert said.err.rstrip().splitlines()[-1] == f"sitegen check: note: {hint}", said.err
    (tmp_path / "sitegen.toml").write_text("", encoding="utf-8")
    assert main(["paper"]) == 2
    assert "so this ran on the built-in defaults" not in capsys.readouterr().err


def test_a_missing_default_catalog_is_named_as_the_default(tmp_path, capsys):
    """A sitegen.toml without [paths] catalog, in a folder without the demo's catalog: the error
    says the path was the default, and how to name another; a catalog set by the user that is not
    there gets the plain error."""
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("[analysis]\nsurface_sigma_vox = 1.5\n")
    assert main(["build", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert (f"{tmp_path / 'content' / 'crops_demo.csv'}: cannot read the catalog (No such file or "
            f"directory); [paths] catalog is not set, so this is its default, the demo's catalog "
            f"under {tmp_path}: set [paths] catalog in sitegen.toml, or pass --catalog "
            "(`sitegen new` starts a project with a catalog of its own)") in err
    # Set by the user, in the file or on the command line (even to the default's own path), or
    # there but unreadable as a catalog: the plain error.
    for text, argv in (('[paths]\ncatalog = "mine.csv"\n', []),
                       ('[paths]\ncatalog = "content/crops_demo.csv"\n', []),
                       ("", ["--catalog", str(tmp_path / "content" / "crops_demo.csv")])):
        cfg.write_text(text)
        assert main(["build", "--config", str(cfg), *argv]) == 2
        err = capsys.readouterr().err
        assert "cannot read the catalog" in err and "is not set" not in err, (text, argv)
    (tmp_path / "content").mkdir()
    (tmp_path / "content" / "crops_demo.csv").write_text("crop;dataset\n")
    cfg.write_text("")
    assert main(["build", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "missing column(s)" in err and "is not set" not in err


def test_a_render_cache_that_holds_the_project_is_refused(tmp_path, capsys):
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text('[paths]\nrender_cache = "."\n')
    assert main(["build", "--config", str(cfg), "--render-only"]) == 2
    assert f"[paths] render_cache = {tmp_path}: it is the project folder" in capsys.readouterr().err


def test_an_interrupted_paper_render_does_not_lock_its_folder(tmp_path):
    """The stamp is written last, so an interrupted paper render leaves the folder without one;
    it still holds only sitegen's own files, and the next run may write there."""
    from sitegen.config import load_config

    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    paper = tmp_path / "paper" / "generated"
    paper.mkdir(parents=True)
    for name in ("numbers.tex", "quantities.json", "table-overall.tex", "wrapper.fdb_latexmk"):
        (paper / name).write_text("partial")
    assert load_config(cfg).paper_problem() is None
    (paper / "notes.txt").write_text("mine")
    assert "holds files sitegen did not write" in load_config(cfg).paper_problem()


@pytest.mark.parametrize("argv", [["build", "--render-only", "--crop", "crop9001"],
                                  ["build", "--render-only", "--workers", "2"],
                                  ["build", "--render-only", "--scheduler", "tcp://127.0.0.1:1"],
                                  ["build", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
                                  ["serve", "--render-only", "--workers", "2", "--port", "0"]])
def test_more_options_that_would_do_nothing_are_refused(tmp_path, capsys, argv):
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    assert main([argv[0], "--config", str(cfg), *argv[1:]]) == 2
    err = capsys.readouterr().err
    assert "would do nothing" in err or "not both" in err


def test_measure_refuses_a_results_folder_that_holds_no_store(tmp_path, capsys):
    """A mistyped --results used to become a new store of one manifest.json, silently: measure
    adds figures to a store, so a folder that is missing, empty or holds something else (no
    per-crop table, no manifest) is named instead."""
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text("")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not a store\n")
    for folder in (tmp_path / "no-such-store", tmp_path / "empty", tmp_path / "other"):
        if folder.name == "empty":
            folder.mkdir()
        assert main(["measure", "--config", str(cfg), "--results", str(folder)]) == 2
        assert (f"--results {folder}: no results store there; `sitegen build` makes one"
                in capsys.readouterr().err)
    assert not (tmp_path / "no-such-store").exists()
    assert not any((tmp_path / "empty").iterdir())
    assert [p.name for p in (tmp_path / "other").iterdir()] == ["notes.txt"]


def test_a_path_given_on_the_command_line_is_named_as_it_was_given(tmp_path, capsys):
    """A folder the user passed as --site is refused as '--site DIR', not as the '[paths] site'
    they never set; the file it names is one they wrote, not a hidden lock file."""
    (tmp_path / "sitegen.toml").write_text("")
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    (other / ".build.lock").write_text("")
    assert main(["build", "--config", str(tmp_path / "sitegen.toml"), "--render-only",
                 "--results", str(tmp_path / "r"), "--site", str(other)]) == 2
    err = capsys.readouterr().err
    assert f"--site {other}: the folder holds files sitegen did not write" in err
    assert "e.g. 'notes.txt'" in err and "[paths] site" not in err
    # Set in the file, it is named as the file sets it.
    (tmp_path / "sitegen.toml").write_text(f'[paths]\nsite = "{other}"\n')
    assert main(["build", "--config", str(tmp_path / "sitegen.toml"), "--render-only",
                 "--results", str(tmp_path / "r")]) == 2
    assert f"[paths] site = {other}: the folder holds files" in capsys.readouterr().err


def test_strict_fails_a_build_that_warned_and_passes_one_that_did_not(tmp_path, capsys):
    """`build --strict` exits 1 after a build that logged a warning (here a page's front-matter
    key that no page has), with everything written as without it; a build without warnings
    passes it, and the warning alone does not fail a build without --strict."""

    from sitegen.console import WARNING_LINE

    _, cfg = _imported_study_project(tmp_path)
    assert main(["build", "--config", str(cfg), "--render-only", "--strict"]) == 0
    err = capsys.readouterr().err
    assert not [line for line in err.splitlines() if WARNING_LINE.match(line)]
    assert "--strict" not in err
    pages = tmp_path / "content" / "pages"
    pages.mkdir(parents=True)
    (pages / "notes.md").write_text("---\ntitle: Notes\nauthor: me\n---\nText.\n")
    assert main(["build", "--config", str(cfg), "--render-only"]) == 0
    assert "warning: " in capsys.readouterr().err
    (tmp_path / "site" / "notes.html").unlink()
    assert main(["build", "--config", str(cfg), "--render-only", "--strict"]) == 1
    err = capsys.readouterr().err
    assert "front matter 'author' is not a key a page has" in err
    assert "sitegen build: --strict: the build warned 1 time(s) (above), so it fails" in err
    assert (tmp_path / "site" / "notes.html").is_file()   # written all the same


@pytest.mark.parametrize("line, warns", [
    ("warning: catalog.csv: tissue 'Kidny' ...", True),
    ("  crop1033: warning: 12 voxels ...", True),
    ("  crop1033: cell 7, 1200 patch faces, bd-clip 0.010 (3.1 s)", False),
    ("store: set aside 2 crops (no warning: they are kept)", False),
])
def test_the_log_counts_its_warning_lines(line, warns):
    from sitegen import console

    before = console.warnings_logged()
    console.log(line)
    assert console.warnings_logged() - before == int(warns)


def test_a_navigation_typo_stops_the_build_before_any_crop_is_read(tmp_path, capsys):
    assert main(["new", str(tmp_path)]) == 0
    cfg = tmp_path / "sitegen.toml"
    cfg.write_text(cfg.read_text(encoding="utf-8").replace(
        "[site]\n", '[site]\nnav = ["index", "gallary"]\n'), encoding="utf-8")
    capsys.readouterr()
    assert main(["build", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "[site] nav: 'gallary' is not a page of this site (did you mean 'gallery'?)" in err
    assert not (tmp_path / "results").exists()


def test_strict_counts_a_libraries_python_warning_as_a_warning_of_the_build(tmp_path, capsys,
                                                                           monkeypatch):
    """A Python warning issued during the build (a library's, such as zarr's on a crop's
    metadata) is a line of the build's log, and --strict counts it."""
    import warnings

    from sitegen.render import site

    _, cfg = _imported_study_project(tmp_path)
    gather = site.gather

    def warned_gather(*args, **kwargs):
        warnings.warn("Object at crop/labels is not recognized as a component of a Zarr "
                      "hierarchy.", UserWarning)
        return gather(*args, **kwargs)

    monkeypatch.setattr(site, "gather", warned_gather)
    assert main(["build", "--config", str(cfg), "--render-only", "--strict"]) == 1
    err = capsys.readouterr().err
    assert ("warning: UserWarning: Object at crop/labels is not recognized as a component of a "
            "Zarr hierarchy. (test_cli.py:") in err
    assert "the build warned 1 time(s) (above), so it fails" in err
