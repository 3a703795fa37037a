"""Catalog and configuration behaviour a mutation review of catalog.py and config.py found
unpinned: names, empty fields, extras, sources and their identity, the BOM, [data] validation,
type errors, path clashes, overrides and defaults."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sitegen.analysis.suite import SuiteParams
from sitegen.catalog import dataset_mismatches, load_catalog, shared_sources
from sitegen.config import DataConfig, PathsConfig, load_config
from sitegen.errors import CatalogError, ConfigError
from sitegen.render.stamp import STAMP_FILE
from test_catalog import GOOD, HEADER, _write
from test_config import _cfg

ROOT = Path(__file__).resolve().parents[1]
GT = "recon-1/labels/groundtruth"


def _error(exc_type, fn, *args):
    with pytest.raises(exc_type) as caught:
        fn(*args)
    return str(caught.value)


# --- the catalog --------------------------------------------------------------------------------

@pytest.mark.parametrize("row", ["-crop1,ds-1,Liver,Chemical,,x,phantom:sphere\n",
                                 "_crop1,ds-1,Liver,Chemical,,x,phantom:sphere\n"])
def test_a_crop_name_must_start_with_a_letter_or_digit(tmp_path, row):
    """The safe-name rule: 'starting with a letter or digit' (no leading punctuation)."""
    path = _write(tmp_path, row)
    with pytest.raises(CatalogError, match=r"row 2 .*field 'crop' .* is not a safe name .*starting "
                                           r"with a letter or digit"):
        load_catalog(path)


def test_a_dataset_name_must_start_with_a_letter_or_digit(tmp_path):
    path = _write(tmp_path, "crop1,_ds,Liver,Chemical,,x,phantom:sphere\n")
    with pytest.raises(CatalogError, match=r"row 2 \(crop1\): field 'dataset' '_ds' is not a safe name"):
        load_catalog(path)


def test_a_local_folder_whose_name_begins_with_phantom_is_a_path(tmp_path):
    """Only 'phantom:<recipe>' is a phantom recipe: a relative folder 'phantoms/crop1' is a local
    path, validated and resolved against the catalog's folder like any other."""
    catalog = load_catalog(_write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,phantoms/crop1\n"))
    entry = catalog["crop1"]
    assert not entry.is_phantom
    assert catalog.resolve_source(entry) == str((tmp_path / "phantoms" / "crop1").resolve())


def test_an_unknown_crop_is_a_key_error(tmp_path):
    catalog = load_catalog(_write(tmp_path, GOOD))
    assert catalog["crop1"].crop == "crop1"
    with pytest.raises(KeyError):
        catalog["crop2"]


def test_a_bare_tilde_is_the_users_home(tmp_path, monkeypatch):
    """'~' alone, like '~/x', is the user's home folder, not a folder named ~ beside the catalog."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    catalog = load_catalog(_write(tmp_path, "crop7,ds-1,Heart,Rapid HPF,,x,~\n"))
    assert catalog.resolve_source(catalog["crop7"]) == str(tmp_path / "home")


def test_an_absolute_source_is_returned_as_written(tmp_path):
    """resolve_source makes a *relative* local path absolute; an absolute one is left as written."""
    source = "/data/../data/crop7"
    catalog = load_catalog(_write(tmp_path, f"crop7,ds-1,Heart,Rapid HPF,,x,{source}\n"))
    assert catalog.resolve_source(catalog["crop7"]) == source


def test_a_relative_source_climbing_out_of_the_catalogs_folder_is_normalized(tmp_path):
    """'../data/crop1' beside a catalog in tmp/ is tmp's parent's data/crop1, with no '..' left."""
    catalog = load_catalog(_write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,../data/crop1\n"))
    resolved = catalog.resolve_source(catalog["crop1"])
    assert resolved == str(tmp_path.parent.resolve() / "data" / "crop1")
    assert ".." not in Path(resolved).parts


def test_blanks_around_a_field_are_no_part_of_it(tmp_path):
    """A spreadsheet's padded cells: ' Chemical ' is the prep 'Chemical', ' crop1 ' the crop
    'crop1' (a safe name), and the source is read without its blanks."""
    path = _write(tmp_path, " crop1 , ds-1 , Liver , Chemical , g , a , phantom:sphere \n")
    entry = load_catalog(path)["crop1"]
    assert (entry.crop, entry.dataset, entry.tissue, entry.prep, entry.region_group,
            entry.anatomy, entry.source) == ("crop1", "ds-1", "Liver", "Chemical", "g", "a",
                                             "phantom:sphere")


def test_an_empty_crop_field_is_named_as_empty(tmp_path):
    """With no crop name, the error names the file, the row and the field, and no '()'."""
    path = _write(tmp_path, ",ds-1,Liver,Chemical,,x,phantom:sphere\n")
    assert _error(CatalogError, load_catalog, path) == f"{path}: row 2: field 'crop' is empty"


@pytest.mark.parametrize("field,row", [
    ("dataset", "crop1,,Liver,Chemical,,x,phantom:sphere\n"),
    ("tissue", "crop1,ds-1,,Chemical,,x,phantom:sphere\n"),
])
def test_an_empty_dataset_or_tissue_is_named_as_empty(tmp_path, field, row):
    path = _write(tmp_path, row)
    assert _error(CatalogError, load_catalog, path) == f"{path}: row 2 (crop1): field '{field}' is empty"


def test_more_columns_are_kept_as_extras_and_only_they(tmp_path):
    """'more columns are kept as extras': the extra columns alone, and an extra column that a row
    cut short lacks is an empty string."""
    path = _write(tmp_path, GOOD.rstrip("\n") + ",n1,3\n",
                  "crop2,ds-1,Liver,Chemical,,x,phantom:sphere\n",
                  header=HEADER.rstrip("\n") + ",notes,score\n")
    catalog = load_catalog(path)
    assert dict(catalog["crop1"].extras) == {"notes": "n1", "score": "3"}
    assert dict(catalog["crop2"].extras) == {"notes": "", "score": ""}


def test_a_plain_paths_percent_sign_is_part_of_its_folder_name(tmp_path):
    """Only a URL's path is percent-decoded; in a plain path 'jrc%5Fa-1' is a folder of that name,
    so it is another dataset than 'jrc_a-1'."""
    path = _write(tmp_path, f"crop1,jrc_a-1,Liver,Chemical,,x,/d/jrc%5Fa-1/jrc%5Fa-1.zarr/{GT}/crop1\n")
    assert dataset_mismatches(load_catalog(path)) == [
        "row 2 (crop1): field 'dataset' is 'jrc_a-1' but its source lies in the dataset "
        "'jrc%5Fa-1'; the site and the tables name the dataset the field names"]


def test_a_remote_source_with_a_trailing_slash_reads_the_same_data(tmp_path):
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,a,s3://b/ds/crop1\n",
                  "crop2,ds,Liver,Chemical,,a,s3://b/ds/crop1/\n")
    assert shared_sources(load_catalog(path)) == [
        "row 3 (crop2) reads the same data as crop1 (s3://b/ds/crop1); both are analysed and "
        "counted as crops of their own"]


def test_an_absolute_path_through_dotdot_reads_the_same_folder(tmp_path):
    folder = tmp_path / "data" / "crop1"
    path = _write(tmp_path, f"crop1,ds,Liver,Chemical,,a,{folder}\n",
                  f"crop2,ds,Liver,Chemical,,a,{tmp_path}/data/../data/crop1\n")
    assert shared_sources(load_catalog(path)) == [
        f"row 3 (crop2) reads the same data as crop1 ({folder.resolve()}); both are analysed and "
        "counted as crops of their own"]


def test_a_catalog_saved_with_a_byte_order_mark_loads(tmp_path):
    """A spreadsheet's 'CSV UTF-8' starts with a BOM; it is no part of the first column's name."""
    path = tmp_path / "crops.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (HEADER + GOOD).encode("utf-8"))
    assert [e.crop for e in load_catalog(path)] == ["crop1"]


def test_the_separator_hint_looks_at_the_header_row_only(tmp_path):
    """A one-column header without a semicolon is not 'separated by semicolons' because a later
    row holds one."""
    path = _write(tmp_path, "crop1;x\n", header="crop\n")
    message = _error(CatalogError, load_catalog, path)
    assert message.endswith("in the header row") and "semicolons" not in message


@pytest.mark.parametrize("rows", [(), ("\n", "\n")])
def test_a_catalog_without_rows_is_refused(tmp_path, rows):
    path = _write(tmp_path, *rows)
    assert _error(CatalogError, load_catalog, path) == f"{path}: the catalog has no rows"


def test_a_catalog_read_by_a_relative_path_keeps_its_folder(tmp_path, monkeypatch):
    """The catalog's path is absolute, so a relative source still resolves against the catalog's
    folder after the current folder changes."""
    _write(tmp_path, "crop1,ds-1,Liver,Chemical,,x,data/crop1\n")
    monkeypatch.chdir(tmp_path)
    catalog = load_catalog("crops.csv")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert catalog.path == (tmp_path / "crops.csv").resolve()
    assert catalog.resolve_source(catalog["crop1"]) == str((tmp_path / "data" / "crop1").resolve())


# --- the configuration --------------------------------------------------------------------------

@pytest.mark.parametrize("value,shown", [("0", "0.0"), ("-1", "-1.0"), ("inf", "inf"), ("nan", "nan")])
def test_the_read_timeout_must_be_a_finite_positive_number(tmp_path, value, shown):
    path = _cfg(tmp_path, f"[data]\nread_timeout_s = {value}\n")
    assert _error(ConfigError, load_config, path) == (
        f"{path}: data.read_timeout_s must be a finite number > 0, got {shown}")


@pytest.mark.parametrize("value,message", [
    ("[]", "data.ecs_classes: must name at least one label class"),
    ('["ecs", ""]', "data.ecs_classes: class names must be non-empty"),
    ('["ecs", 1]', "data.ecs_classes must be a list of strings, got [\"ecs\", 1]"),
    # The cells' own labels as ECS: the build ran, every cell voxel also ECS, with a warning
    # per crop, and another cell chosen.
    ('["ecs", "cell"]', "data.ecs_classes: 'cell' is the crop's cell instance labels, not an "
                        "ECS class (the study's are 'ecs' and 'bm')"),
    # A path: every crop failed alike on zarr's "The path '../cell' is invalid".
    ('["ecs", "../cell"]', "data.ecs_classes: '../cell': a class is a group of the crop, named "
                           "without a path"),
])
def test_ecs_classes_must_name_label_classes(tmp_path, value, message):
    path = _cfg(tmp_path, f"[data]\necs_classes = {value}\n")
    assert _error(ConfigError, load_config, path) == f"{path}: {message}"


@pytest.mark.parametrize("line,message", [
    ("[analysis]\nbbox_pad_vox = 1.5", "analysis.bbox_pad_vox must be an integer, got 1.5"),
    ("[analysis]\nbbox_pad_vox = true", "analysis.bbox_pad_vox must be an integer, got true"),
    ("[analysis]\nworking_voxel_nm = true", "analysis.working_voxel_nm must be a number, got true"),
    ("[data]\nscale = 3", "data.scale must be a string, got 3"),
    ("[paths]\nsite = 3", "paths.site must be a path (string), got 3"),
    ('[paths]\nsite = ""', "paths.site must be a path (string), got \"\""),
    ('[suite]\nroughness_scales_nm = "30"', "suite.roughness_scales_nm must be a list of numbers, "
                                            "got \"30\""),
    ("[suite]\nroughness_scales_nm = [true, 60.0]", "suite.roughness_scales_nm must be a list of "
                                                     "numbers, got [true, 60.0]"),
    # A table, and a string holding a quote, as TOML would write them.
    ("[data]\nscale = { level = 0 }", "data.scale must be a string, got a table"),
    ("[analysis]\nworking_voxel_nm = 'say \"16\"'", "analysis.working_voxel_nm must be a "
                                                   "number, got \"say \\\"16\\\"\""),
    ("[suite]\nroughness_scales_nm = []", "suite.roughness_scales_nm must list at least one "
                                           "number, got []"),
])
def test_a_value_of_the_wrong_type_is_named_with_the_type_it_must_be(tmp_path, line, message):
    """TOML's true is no number, 1.5 no integer, "" no path: each is refused, naming the key and
    what it must be."""
    path = _cfg(tmp_path, line + "\n")
    assert _error(ConfigError, load_config, path) == f"{path}: {message}"


def test_a_known_table_given_as_a_plain_value_is_refused(tmp_path):
    path = _cfg(tmp_path, 'paths = "x"\n')
    assert _error(ConfigError, load_config, path) == f"{path}: [paths] must be a table, got 'x'"


def test_a_relative_path_through_dotdot_is_normalized_so_a_clash_is_seen(tmp_path):
    """'sub/../results' is the results folder: the site set so is refused as the store."""
    config = load_config(_cfg(tmp_path, '[paths]\nresults = "results"\nsite = "sub/../results"\n'))
    assert config.path("site") == (tmp_path / "results").resolve()
    problem = config.output_problem()
    assert problem is not None and "it is the results store" in problem


@pytest.mark.parametrize("key,check", [("site", "output_problem"), ("paper", "paper_problem")])
def test_the_site_or_paper_folder_may_not_be_the_configuration_file(tmp_path, key, check):
    path = _cfg(tmp_path, f'[paths]\n{key} = "sitegen.toml"\n')
    config = load_config(path)
    assert config.source == path.resolve()
    problem = getattr(config, check)()
    assert problem is not None and problem.startswith(f"[paths] {key} = {path.resolve()}: ")
    assert f"it is the configuration ({path.resolve()})" in problem


@pytest.mark.parametrize("key,check", [("site", "output_problem"), ("paper", "paper_problem")])
def test_a_site_or_paper_folder_that_is_a_file_is_refused(tmp_path, key, check):
    (tmp_path / "notes.txt").write_text("mine")
    config = load_config(_cfg(tmp_path, f'[paths]\n{key} = "notes.txt"\n'))
    assert getattr(config, check)() == (f"[paths] {key} = {tmp_path / 'notes.txt'}: it is a file, "
                                        "not a folder")


def test_a_folder_sitegen_stamped_may_be_written_again(tmp_path):
    """An existing site or paper folder 'must be one sitegen wrote (its stamp) or empty': with
    the stamp, whatever else it holds, it is no problem."""
    config = load_config(_cfg(tmp_path, '[paths]\nsite = "site"\npaper = "paper"\n'))
    for name, other in (("site", "index.html"), ("paper", "notes.txt")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / other).write_text("x")
        (folder / STAMP_FILE).write_text("{}")
    assert config.paper_problem() is None
    assert config.output_problem() is None


def test_an_unknown_path_override_is_a_config_error(tmp_path):
    config = load_config(_cfg(tmp_path, ""))
    with pytest.raises(ConfigError, match=re.escape("unknown path override(s): nosuch")):
        config.with_paths(nosuch="x")


def test_a_relative_override_is_relative_to_the_current_folder(tmp_path, monkeypatch):
    """Command-line overrides are relative to the current folder, not the configuration's."""
    project = tmp_path / "proj"
    project.mkdir()
    work = tmp_path / "work"
    work.mkdir()
    config = load_config(_cfg(project, ""))
    monkeypatch.chdir(work)
    assert config.with_paths(results="r").path("results") == work.resolve() / "r"


def test_without_a_path_the_current_folders_sitegen_toml_is_read(tmp_path, monkeypatch):
    """'With no path, ./sitegen.toml is read if it exists, and the defaults are used otherwise.'"""
    monkeypatch.chdir(tmp_path)
    config = load_config()
    assert config.source is None and config.root == tmp_path.resolve()
    assert config.paths == PathsConfig() and config.data == DataConfig()
    (tmp_path / "sitegen.toml").write_text('[site]\ntitle = "Mine"\n')
    config = load_config()
    assert config.site.title == "Mine"
    assert config.source == (tmp_path / "sitegen.toml").resolve()


def test_the_defaults_are_the_documented_ones():
    """The defaults config.py's docstring states for [paths] and [data]."""
    paths = PathsConfig()
    assert (paths.catalog, paths.results, paths.site, paths.paper, paths.phantom_cache) == (
        Path("content/crops_demo.csv"), Path("results"), Path("site"), Path("paper/generated"),
        Path(".cache/phantoms"))
    data = DataConfig()
    assert data.ecs_classes == ("ecs",) and data.scale == "s0"


def test_the_shipped_configuration_restates_the_defaults():
    """The shipped sitegen.toml ('every key is optional') lists values to show where they live:
    its [paths], [data] and [suite] are the defaults, as its [analysis] is (test_config)."""
    config = load_config(ROOT / "sitegen.toml")
    assert config.paths == PathsConfig()
    assert config.data == DataConfig()
    assert config.suite == SuiteParams()


# --- bugs the review found, each fixed ------------------------------------------------------------

def test_an_absolute_site_path_through_dotdot_is_seen_to_be_the_store(tmp_path):
    """An absolute [paths] value is resolved as a relative one is: '/p/sub/../results' is the
    results store, so the site set so is refused (a build would otherwise replace the store)."""
    (tmp_path / "sub").mkdir()
    config = load_config(_cfg(tmp_path, f'[paths]\nresults = "{tmp_path}/results"\n'
                                        f'site = "{tmp_path}/sub/../results"\n'))
    assert config.path("site") == config.path("results") == (tmp_path / "results").resolve()
    problem = config.output_problem()
    assert problem is not None and "it is the results store" in problem


def test_an_absolute_site_path_through_a_link_to_the_store_is_refused(tmp_path):
    (tmp_path / "results").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "results")
    config = load_config(_cfg(tmp_path, f'[paths]\nresults = "results"\nsite = "{tmp_path}/link"\n'))
    problem = config.output_problem()
    assert problem is not None and "it is the results store" in problem


@pytest.mark.parametrize("line,key,what", [
    ("[analysis]\nworking_voxel_nm = 1" + "0" * 400, "analysis.working_voxel_nm", "a number"),
    ("[analysis]\nbbox_pad_vox = 1" + "0" * 400, "analysis.bbox_pad_vox", "an integer"),
    ("[suite]\nroughness_scales_nm = [30, 1" + "0" * 30 + "]", "suite.roughness_scales_nm",
     "a list of numbers"),
])
def test_an_integer_beyond_tomls_64_bits_is_a_config_error(tmp_path, line, key, what):
    """TOML integers are 64-bit; Python's parser reads any length, and a 401-digit one once
    ended the run in an OverflowError from float(). Now one error naming the key."""
    path = _cfg(tmp_path, line + "\n")
    digits = len(line.rsplit("1", 1)[1].rstrip("]")) + 1
    assert _error(ConfigError, load_config, path) == (
        f"{path}: {key} must be {what}, got an integer of {digits} digits, beyond TOML's 64 bits")


def test_a_bad_byte_after_a_byte_order_mark_is_on_the_line_that_holds_it(tmp_path):
    """The byte order mark is no part of the text: a byte that is not UTF-8 at the start of row 2
    is on line 2 with the mark as without it."""
    row = "\xd6,ds,Liver,Chemical,,x,phantom:sphere\n".encode("latin-1")
    for bom in (b"", b"\xef\xbb\xbf"):
        path = tmp_path / "crops.csv"
        path.write_bytes(bom + HEADER.encode() + row)
        assert _error(CatalogError, load_catalog, path).startswith(
            f"{path}: line 2 is not UTF-8 text (byte b'\\xd6')")


def test_a_one_slash_file_url_is_read_from_its_absolute_path(tmp_path):
    """'file:/data/crop1' is a file URL (RFC 8089's short form) of /data/crop1: it is not
    joined to the catalog's folder, and it reads the same data as the plain path."""
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,x,file:/data/crop1\n",
                  "crop2,ds,Liver,Chemical,,x,/data/crop1\n")
    catalog = load_catalog(path)
    from sitegen.io import local_path

    assert local_path(catalog.resolve_source(catalog["crop1"])) == Path("/data/crop1")
    assert shared_sources(catalog) == [
        "row 3 (crop2) reads the same data as crop1 (/data/crop1); both are analysed and "
        "counted as crops of their own"]


def test_a_file_url_of_a_relative_path_is_refused(tmp_path):
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,x,file:data/crop1\n")
    assert _error(CatalogError, load_catalog, path).startswith(
        f"{path}: row 2 (crop1): field 'source' 'file:data/crop1' is a file: URL of a relative path")


def test_a_spreadsheets_empty_trailing_columns_are_left_out(tmp_path):
    """'...,source,,' (a spreadsheet's empty trailing columns) loads; the unnamed columns are no
    extras. A value under an unnamed column is refused, naming the row and the column."""
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,x,phantom:sphere,,\n",
                  header=HEADER.rstrip("\n") + ",,\n")
    assert dict(load_catalog(path)["crop1"].extras) == {}
    path = _write(tmp_path, "crop1,ds,Liver,Chemical,,x,phantom:sphere,,note\n",
                  header=HEADER.rstrip("\n") + ",,\n")
    assert _error(CatalogError, load_catalog, path) == (
        f"{path}: row 2 (crop1): column 9 has no name in the header row but holds 'note'; name "
        "the column or leave it empty")


def test_an_interrupted_paper_render_with_suite_numbers_does_not_lock_its_folder(tmp_path):
    """numbers-suite.tex is written before the stamp: an interrupted render that left it must
    not make the folder one of files sitegen did not write (added after a mutation review)."""
    from sitegen.render.paper import NUMBERS_FILE, SUITE_NUMBERS_FILE

    config = load_config(_cfg(tmp_path, '[paths]\npaper = "paper"\n'))
    (tmp_path / "paper").mkdir()
    for name in (NUMBERS_FILE, SUITE_NUMBERS_FILE):
        (tmp_path / "paper" / name).write_text("% partial\n")
    assert config.paper_problem() is None
