"""Tests from a mutation review of today's additions: the stamp's record of the renderer's
outputs, check's stale lines and advice, the [data] settings a render-only build quotes, the
site address from the environment, and the render-only guard.

Each expected value comes from the docstrings (or from the data written here), never from the
code's own output.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sitegen.check import _stale
from sitegen.config import DataConfig
from sitegen.errors import ConfigError
from sitegen.render.quantities import quoted_data
from sitegen.render.stamp import STAMP_FILE, changed_outputs, read_stamp, write_stamp
from sitegen.render.urls import SITE_URL_ENV, site_url_from_env
from sitegen.store import Store


def _output(tmp_path: Path, **stamp) -> tuple[Path, Store]:
    """A one-file output folder beside a one-file store, stamped."""
    store_root = tmp_path / "store"
    store_root.mkdir()
    (store_root / "membrane_topology_per_crop.csv").write_text("crop\nc1\n")
    store = Store(store_root)
    out = tmp_path / "out"
    out.mkdir()
    (out / "page.html").write_text("<p>1.00</p>\n")
    write_stamp(out, store, what="site", outputs=["page.html"], **stamp)
    return out, store


# -- stamp.py --------------------------------------------------------------------------------

def test_a_recorded_file_replaced_by_a_folder_is_named_removed(tmp_path):
    """output_digest digests the names that exist *as a file*: a page turned into a folder is
    gone as the renderer wrote it, and is named removed (not read as a file)."""
    out, _ = _output(tmp_path)
    (out / "page.html").unlink()
    (out / "page.html").mkdir()
    assert changed_outputs(read_stamp(out), out) == ["page.html removed"]


def test_the_stamp_is_never_among_its_own_outputs(tmp_path):
    """write_stamp: 'The stamp itself is never among them', even when the caller lists it (a
    folder listing taken after an earlier stamp was written)."""
    out, store = _output(tmp_path)
    write_stamp(out, store, what="site", outputs=["page.html", STAMP_FILE])
    stamp = read_stamp(out)
    assert sorted(stamp["outputs"]) == ["page.html"]
    assert changed_outputs(stamp, out) == []


# -- check.py: the altered-files line beside every other reason ------------------------------

def _altered(out: Path) -> str:
    return (f"site {out}: 1 file(s) differ from what sitegen wrote (page.html changed); run "
            "`FIX` to write them again")


def test_an_edited_output_is_named_beside_a_changed_store(tmp_path):
    out, store = _output(tmp_path)
    (out / "page.html").write_text("<p>9.99</p>\n")
    (store.root / "membrane_topology_per_crop.csv").write_text("crop\nc2\n")
    lines = _stale("site", out, store, fix="FIX")
    assert len(lines) == 2, lines
    assert lines[0] == (f"site {out} is stale: the store changed since it was rendered "
                        "(membrane_topology_per_crop.csv changed); run `FIX`")
    assert lines[1] == _altered(out)


def test_an_edited_output_is_named_beside_changed_inputs(tmp_path):
    out, store = _output(tmp_path, inputs={"sitegen.toml [site]": "aaa"})
    (out / "page.html").write_text("<p>9.99</p>\n")
    lines = _stale("site", out, store, {"sitegen.toml [site]": "bbb"}, fix="FIX")
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"site {out} is stale: its pages, templates, catalog or settings "
                               "changed since it was rendered")
    assert lines[1] == _altered(out)


def test_an_edited_output_is_named_beside_a_store_newer_than_the_output(tmp_path):
    out, store = _output(tmp_path)
    (out / "page.html").write_text("<p>9.99</p>\n")
    newest = max(p.stat().st_mtime for p in out.rglob("*") if p.is_file())
    data = store.root / "membrane_topology_per_crop.csv"
    os.utime(data, (newest + 100, newest + 100))
    lines = _stale("site", out, store, fix="FIX")
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"site {out} is older than the store")
    assert lines[1] == _altered(out)


# -- check.py: the advice for another configuration -------------------------------------------

def _config_from(source: Path):
    from sitegen.config import load_config

    source.parent.mkdir(parents=True, exist_ok=True)
    source.write_text("")
    return load_config(source)


def test_the_advice_to_measure_carries_the_configuration_too(tmp_path, monkeypatch):
    """'each suggested command gets its --config': build, paper and measure alike."""
    monkeypatch.chdir(tmp_path)
    config = _config_from(tmp_path / "other.toml")
    assert config.advice(["run `sitegen measure`"]) == [
        "run `sitegen measure --config other.toml`"]


def test_a_configuration_outside_the_working_folder_is_named_by_its_full_path(tmp_path,
                                                                             monkeypatch):
    """A path from the working folder does not exist for a file outside it: the advice must
    name the file so that it runs as written, i.e. by its absolute path."""
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    source = (tmp_path / "elsewhere" / "study.toml").resolve()
    config = _config_from(source)
    assert config.advice(["run `sitegen build`"]) == [
        f"run `sitegen build --config {source}`"]


# -- quantities.py: quoted_data ---------------------------------------------------------------

def _manifest(*sources):
    return {"crops": {f"c{i}": {"source": dict(s)} for i, s in enumerate(sources)}}


def test_crops_read_the_configurations_way_quote_it_without_a_warning(tmp_path):
    """Recorded values equal to the configuration's (the manifest holds JSON lists, the
    configuration tuples) describe the numbers: nothing to warn about."""
    data = DataConfig(ecs_classes=("ecs", "bm"), scale="s0")
    quoted, notes = quoted_data(data, _manifest({"ecs_classes": ["ecs", "bm"], "scale": "s0"},
                                               {"ecs_classes": ["ecs", "bm"], "scale": "s0"}))
    assert notes == []
    assert quoted == data


def test_crops_read_with_different_values_keep_the_configurations(tmp_path):
    """A partial rebuild: two crops, two recorded values of a key, neither the configuration's.
    The configuration's is quoted, with a line about the partial rebuild."""
    data = DataConfig(scale="s0")
    quoted, notes = quoted_data(data, _manifest({"scale": "s1"}, {"scale": "s2"}))
    assert quoted.scale == "s0"
    assert len(notes) == 1 and "different [data] scale (a partial rebuild)" in notes[0]


def test_a_crop_beside_one_read_the_configurations_way_is_a_partial_rebuild(tmp_path):
    """Only when *every* crop records another value is that value quoted: one crop read with
    s0 (the configuration's) and one with s1 is a partial rebuild."""
    data = DataConfig(scale="s0")
    quoted, notes = quoted_data(data, _manifest({"scale": "s0"}, {"scale": "s1"}))
    assert quoted.scale == "s0"
    assert len(notes) == 1 and "partial rebuild" in notes[0]


def test_recorded_settings_that_are_not_valid_leave_the_configurations(tmp_path):
    """An empty recorded ECS class list is no valid DataConfig: the configuration's is quoted,
    with a line saying the record is not valid, and nothing raises."""
    data = DataConfig()
    quoted, notes = quoted_data(data, _manifest({"ecs_classes": []}))
    assert quoted == data
    assert len(notes) == 1 and "recorded [data] settings are not valid" in notes[0]


# -- urls.py: site_url_from_env ---------------------------------------------------------------

def test_a_blank_site_address_is_no_address(monkeypatch):
    """'None when it is unset or empty': a value of spaces alone (a CI variable left blank)."""
    monkeypatch.setenv(SITE_URL_ENV, "   ")
    assert site_url_from_env() is None


def test_a_site_address_is_http_or_https_only(monkeypatch):
    """'If it is not an http(s) address with a host': a file:// URL with a host is neither."""
    monkeypatch.setenv(SITE_URL_ENV, "file://lab.org/site/")
    with pytest.raises(ConfigError, match="not the address of a site"):
        site_url_from_env()
    monkeypatch.setenv(SITE_URL_ENV, " https://lab.github.io/ecs/ ")
    assert site_url_from_env() == "https://lab.github.io/ecs/"


# -- build.py: the render-only guard ----------------------------------------------------------

def test_a_render_only_build_whose_listed_crops_are_all_set_aside_brings_them_back(tmp_path,
                                                                                   capsys):
    """The guard refuses a store holding none of the catalog's crops *and* no set-aside crop
    the catalog lists: a store whose every listed crop waits in set_aside/ (a narrower catalog
    put it there) is this project's, and the render brings it back."""
    from test_build import BALL, HEADER, _build, _project

    rows = [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n",
            f"crop2,ph-1,Liver,Rapid HPF,,b,{BALL.format(r=128)}\n"]
    cfg = _project(tmp_path, rows)
    assert _build(cfg) == 0
    (tmp_path / "crops.csv").write_text(HEADER + rows[1])
    assert _build(cfg, "--render-only") == 0          # crop1 is set aside
    (tmp_path / "crops.csv").write_text(HEADER + rows[0])
    capsys.readouterr()
    assert _build(cfg, "--render-only") == 0          # held: crop2 alone; set aside: crop1
    err = capsys.readouterr().err
    assert "none of them in the catalog" not in err
    assert "brought back from" in err
    assert sorted(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1"]


# -- page_globals.py: multiple_testing's reachable count and volumes() ------------------------

def _globals(per_crop, tables):
    from types import SimpleNamespace as NS

    from sitegen.render import page_globals

    data = NS(per_crop=per_crop, tables=tables, manifest={}, catalog=None, entries=(),
              published={}, tables_from_store=True)
    ctx = NS(data=data, config=NS(data=DataConfig()), figures=[], assets={}, outlier_crops={},
             env=None, built="", base_url="", suite_files=(), pages=())
    return page_globals.PageGlobals(ctx, "results", page_globals.Stash()).as_globals()


def _per_crop():
    import pandas as pd

    return pd.DataFrame({
        "crop": ["a", "b", "c", "d", "e", "f"],
        "tissue": ["Liver", "Liver", "Liver", "Heart", "Heart", "Heart"],
        "prep": ["Chemical", "Chemical", "Rapid HPF", "Chemical", "Chemical", "Chemical"],
        "dataset": ["d1", "d2", "d3", "d4", "d4", "d4"],
        "region_group": [""] * 6})


def test_the_rows_that_could_pass_are_those_whose_least_p_is_below_005():
    """2 / C(n1 + n2, n1) < 0.05: four against four (2/70) can pass; one against 39 has a least
    p of 2/40 = 0.05 exactly, which is not below 0.05; an empty group (or an unknown size) has
    no p at all. Twenty rows that can pass give about one by chance."""
    import numpy as np
    import pandas as pd

    sizes = [(4, 4)] * 20 + [(1, 39), (0, 5), (np.nan, 6)]
    table = pd.DataFrame({"mw_p": [0.5] * len(sizes), "mw_q": [0.5] * len(sizes),
                          "n_chem": [a for a, _ in sizes], "n_hpf": [b for _, b in sizes]})
    counts = _globals(_per_crop(), {"t": table})["multiple_testing"]("t")
    assert counts["rows"] == "23"
    assert counts["reachable"] == "20"
    assert counts["by_chance"] == "1.0"


def test_the_groups_drawn_from_one_volume_are_counted_by_tissue_and_preparation():
    """(Liver, Chemical) draws from d1 and d2, (Liver, Rapid HPF) from d3 alone, (Heart,
    Chemical) three crops from d4 alone: three groups, two of them from one volume, and the
    other named with its count of volumes."""
    assert _globals(_per_crop(), {})["volumes"]() == {
        "groups": "3", "one": "2", "several": "Liver Chemical, from 2 volumes"}


# -- config.py: _section's per-value messages -------------------------------------------------

def test_a_lone_value_failing_another_fields_check_beside_the_defaults_is_not_named(tmp_path):
    """A 300 nm working voxel fails beside the default calibration sphere, but the file sets a
    2000 nm sphere (at least 4 voxels, 1200 nm): that message would be about a value the file
    does not have. Only the truly bad value is named."""
    from sitegen.config import load_config

    path = tmp_path / "sitegen.toml"
    path.write_text("[analysis]\nworking_voxel_nm = 300.0\ncalibration_radius_nm = 2000.0\n"
                    "surface_sigma_vox = -1.0\n")
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value).splitlines() == [
        f"{path}: analysis.surface_sigma_vox must be a finite number > 0, got -1.0"]


def test_a_render_only_build_of_an_empty_store_is_not_taken_for_another_projects(tmp_path,
                                                                                 capsys):
    """The guard is about a store that *holds rows*, none of them this catalog's: a store with
    no rows at all (a first --render-only) is not another project's store."""
    from test_build import BALL, _build, _project

    cfg = _project(tmp_path, [f"crop1,ph-1,Liver,Chemical,,a,{BALL.format(r=96)}\n"])
    _build(cfg, "--render-only")
    err = capsys.readouterr().err
    assert "none of them in the catalog" not in err
    assert "Traceback" not in err


def test_a_site_address_with_a_port_but_no_host_is_refused(monkeypatch):
    """'an http(s) address with a host': 'https://:8000/site/' names a port and no host."""
    monkeypatch.setenv(SITE_URL_ENV, "https://:8000/site/")
    with pytest.raises(ConfigError, match="not the address of a site"):
        site_url_from_env()


def test_entries_whose_source_is_no_record_leave_the_configurations():
    """Crops that record no [data] settings leave the configuration's: an entry whose source is
    null, or a bare string (no record of keys), is no record, and nothing raises."""
    data = DataConfig(scale="s0")
    manifest = {"crops": {"c1": {"source": None}, "c2": {"source": "scale s1"}}}
    quoted, notes = quoted_data(data, manifest)
    assert quoted == data and notes == []
