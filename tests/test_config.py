"""sitegen.toml: validated once; an unknown key or a bad value is one error naming the key."""

from __future__ import annotations

import re
from dataclasses import FrozenInstanceError
from pathlib import Path

import pytest

from sitegen.analysis.params import Params
from sitegen import config as sitegen_config
from sitegen.config import load_config
from sitegen.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _cfg(tmp_path, text):
    path = tmp_path / "sitegen.toml"
    path.write_text(text)
    return path


def test_defaults_are_specs():
    """SPEC section 1's parameters, each stated once in the specification."""
    p = Params()
    assert p.working_voxel_nm == 16.0
    assert p.surface_sigma_vox == 1.5 and p.surface_level == 0.5
    assert p.calibration_radius_nm == 400.0
    assert p.protrusion_sigma_nm == 60.0 and p.protrusion_lambda == 0.5
    assert p.protrusion_iterations == "published"
    assert p.ecs_facing_radius_vox == 1 and p.ecs_dilate_rings == 2
    assert p.patch_face_vertex_frac == 0.5 and p.cap_trim_vox == 2.0
    assert all(doc for doc in Params.field_docs().values())


def test_suite_defaults_are_specs():
    """SPEC section 2's constants of the wider suite, each as the specification states it."""
    from sitegen.analysis.suite import SuiteParams

    p = SuiteParams()
    assert p.matched_voxel_nm == 8.0                      # "8 nm in the study"
    assert p.narrow_width_nm == 200.0                     # "narrow ones below 200 nm"
    assert p.min_cell_volume_nm3 == 2.56e6                # "cells of at least 2.56e6 nm^3"
    assert p.contact_thresholds_nm == (20.0, 40.0, 80.0, 160.0, 320.0)
    assert p.roughness_scales_nm == (30.0, 60.0, 120.0)
    assert p.protrusion_smoothing_nm == 200.0             # "a 200 nm-smoothed surface"
    assert p.protrusion_amplitude_nm == 10.0              # "amplitude above 10 nm"
    assert p.protrusion_radius_nm == 100.0                # "within 100 nm"
    # Not in SPEC: the flat cut is read off the study's published table (Methods), and the
    # curvature trim follows the analysed cell's sigma_d.
    assert p.flat_curvature_per_nm == 0.002 and p.curvature_face_trim_nm == Params().protrusion_sigma_nm


def test_the_study_configuration_counts_basement_membrane_as_ecs():
    """SPEC "Data": the study counted bm as ECS, and its configuration must do the same."""
    config = load_config(ROOT / "content" / "study.toml")
    assert config.data.ecs_classes == ("ecs", "bm")
    assert config.data.scale == "s0"
    assert config.analysis == Params()


def test_project_config_loads_and_is_frozen():
    config = load_config(ROOT / "sitegen.toml")
    assert config.path("catalog") == ROOT / "content" / "crops_demo.csv"
    assert config.analysis == Params()
    with pytest.raises(FrozenInstanceError):
        config.analysis.working_voxel_nm = 8.0  # type: ignore[misc]


def test_relative_paths_follow_the_config_file(tmp_path):
    config = load_config(_cfg(tmp_path, '[paths]\nresults = "out/store"\n'))
    assert config.path("results") == (tmp_path / "out" / "store").resolve()


def test_unknown_key(tmp_path):
    path = _cfg(tmp_path, "[analysis]\nsurface_sigma = 2.0\n")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: unknown key 'analysis.surface_sigma'")):
        load_config(path)


def test_unknown_table(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown table '\[analysys\]'"):
        load_config(_cfg(tmp_path, "[analysys]\nx = 1\n"))


def test_a_key_outside_every_table_is_named_so(tmp_path):
    path = _cfg(tmp_path, 'title = "x"\n[analysis]\nsurface_sigma_vox = 1.5\n')
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value) == (f"{path}: key 'title' is outside any table: every key goes under "
                                 "one of [paths], [data], [analysis], [suite], [site], [paper]; it "
                                 "is a key of [site]")
    with pytest.raises(ConfigError, match=r"key 'nosuch' is outside any table: every key goes "
                                          r"under one of \[paths\], .*\[paper\]$"):
        load_config(_cfg(tmp_path, "nosuch = 1\n"))


def test_bad_type(tmp_path):
    with pytest.raises(ConfigError, match=r'analysis\.working_voxel_nm must be a number, got "x"'):
        load_config(_cfg(tmp_path, '[analysis]\nworking_voxel_nm = "x"\n'))
    with pytest.raises(ConfigError, match=r'data\.ecs_classes must be a list of strings, got "ecs"'):
        load_config(_cfg(tmp_path, '[data]\necs_classes = "ecs"\n'))


def test_bad_value(tmp_path):
    with pytest.raises(ConfigError, match=r"analysis\.surface_sigma_vox must be a finite number > 0, "
                                          r"got -1\.0"):
        load_config(_cfg(tmp_path, "[analysis]\nsurface_sigma_vox = -1\n"))
    # TOML spells infinity 'inf': refused before any crop is touched (it once reached the
    # analysis and failed every crop as "a sitegen bug").
    with pytest.raises(ConfigError, match=r"analysis\.working_voxel_nm must be a finite number > 0, "
                                          r"got inf"):
        load_config(_cfg(tmp_path, "[analysis]\nworking_voxel_nm = inf\n"))
    with pytest.raises(ConfigError, match=r"suite\.matched_voxel_nm must be a finite number > 0, "
                                          r"got inf"):
        load_config(_cfg(tmp_path, "[suite]\nmatched_voxel_nm = inf\n"))
    with pytest.raises(ConfigError, match=r"suite\.roughness_scales_nm"):
        load_config(_cfg(tmp_path, "[suite]\nroughness_scales_nm = [30.0, inf]\n"))
    # A smoothing that asks for millions of random-walk steps ran for hours on one crop without
    # a word: N = sigma^2 / (2 h^2 lambda) is bounded, and the message gives the count.
    with pytest.raises(ConfigError, match=r"analysis\.protrusion_sigma_nm = 100000 with "
                                          r"protrusion_lambda = 0\.5 at working_voxel_nm = 16 "
                                          r"asks for sigma\^2 / \(2 h\^2 lambda\) = 3\.91e\+07 "
                                          r"smoothing steps, more than the 10000"):
        load_config(_cfg(tmp_path, "[analysis]\nprotrusion_sigma_nm = 100000.0\n"))
    with pytest.raises(ConfigError, match=r"protrusion_lambda = 1e-09 .* = 7\.03e\+09"):
        load_config(_cfg(tmp_path, "[analysis]\nprotrusion_lambda = 1e-9\n"))
    # A finite value whose square overflows, or a voxel whose square underflows to 0, is the
    # same refusal, not an OverflowError's traceback.
    with pytest.raises(ConfigError, match=r"protrusion_sigma_nm = 1e\+200 .* = inf smoothing"):
        load_config(_cfg(tmp_path, "[analysis]\nprotrusion_sigma_nm = 1e200\n"))
    with pytest.raises(ConfigError, match=r"working_voxel_nm = 1e-200 asks .* = inf smoothing"):
        load_config(_cfg(tmp_path, "[analysis]\nworking_voxel_nm = 1e-200\n"
                                   "calibration_radius_nm = 100.0\n"))
    # ... and the study's own values, 14 steps, pass, as does a sigma four times theirs.
    load_config(_cfg(tmp_path, "[analysis]\nprotrusion_sigma_nm = 240.0\n"))
    with pytest.raises(ConfigError, match=r"analysis\.protrusion_iterations must be 'published' or "
                                          r"'calibrated', got 'many'"):
        load_config(_cfg(tmp_path, '[analysis]\nprotrusion_iterations = "many"\n'))
    # A count where a word is asked for is told the words too (it was "must be a string").
    with pytest.raises(ConfigError, match=r"analysis\.protrusion_iterations must be 'published' or "
                                          r"'calibrated', got 12$"):
        load_config(_cfg(tmp_path, '[analysis]\nprotrusion_iterations = 12\n'))


@pytest.mark.parametrize("key", ["published_url", "repo_url"])
@pytest.mark.parametrize("value", ["github.com/avweigel/ecs-analysis", "ftp://lab.org/results",
                                   "https://", "https://lab.org:port/"])
def test_a_published_url_that_is_not_a_web_address_is_refused(tmp_path, value, key):
    """[site] published_url becomes a link of the provenance note, repo_url one of every
    footer: an address without its scheme or host (which a browser would resolve inside the
    site) is refused, naming the key."""
    with pytest.raises(ConfigError, match=rf"site\.{key} must be an http\(s\) address "
                                          r"with a host, got '" + re.escape(value) + "'"):
        load_config(_cfg(tmp_path, f'[site]\n{key} = "{value}"\n'))
    assert getattr(load_config(_cfg(tmp_path, f'[site]\n{key} = ""\n')).site, key) == ""


@pytest.mark.parametrize("line,message", [
    # Each passed validation and then broke the build: no surface at level 1 (every crop
    # failed), a walk that diverged for minutes, a calibration sphere too small to mesh.
    ("surface_level = 1.0", r"analysis\.surface_level must lie in \(0, 1\), got 1\.0"),
    ("protrusion_lambda = 5", r"analysis\.protrusion_lambda must lie in \(0, 1\], got 5"),
    ("calibration_radius_nm = 0.001", r"analysis\.calibration_radius_nm must be at least 4 "
                                      r"working voxels \(64 nm at working_voxel_nm = 16\), "
                                      r"got 0\.001: lower working_voxel_nm or raise"),
    # A sphere of 100 um asked for a phantom of 10^12 voxels: every crop failed with the
    # phantom's error, which named no setting.
    ("calibration_radius_nm = 100000", r"analysis\.calibration_radius_nm must be at most 256 "
                                       r"working voxels \(4096 nm at working_voxel_nm = 16\), "
                                       r"got 100000\.0: the sign is calibrated on a sphere"),
])
def test_values_the_analysis_cannot_run_with_are_refused(tmp_path, line, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_cfg(tmp_path, f"[analysis]\n{line}\n"))


def test_not_toml(tmp_path):
    with pytest.raises(ConfigError, match=r"not valid TOML"):
        load_config(_cfg(tmp_path, "[analysis\n"))


def test_a_configuration_file_not_in_utf8_is_one_error(tmp_path):
    path = tmp_path / "sitegen.toml"
    path.write_bytes('[site]\ntitle = "Zellmembran \u00fcber alles"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match=r"sitegen\.toml: not UTF-8 text \(at byte offset 28\); "
                                          r"TOML files are UTF-8"):
        load_config(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read the configuration file"):
        load_config(tmp_path / "nope.toml")


def test_overrides_replace_paths(tmp_path):
    config = load_config(ROOT / "sitegen.toml").with_paths(results=tmp_path / "r", site=None)
    assert config.path("results") == tmp_path / "r"
    assert config.path("site") == ROOT / "site"


#: (the folder set, the path it is set to, the words of the refusal): every protected pairing of
#: the site (replaced whole), the paper folder (rewritten) and the render cache (pruned).
_CLASHES = [
    ("site", "results", "it is the results store"),
    ("site", "phantoms", "it is the phantom cache"),
    ("site", "render", "it is the render cache"),
    ("site", "crops", "it holds the catalog"),
    ("site", "proj", "it is the project folder"),
    ("render_cache", "results", "it is the results store"),
    ("render_cache", "site", "it is the site"),
    ("render_cache", "paper", "it is the paper folder"),
    ("render_cache", "crops", "it holds the catalog"),
    ("render_cache", "proj", "it is the project folder"),
    ("paper", "results", "it is the results store"),
    ("paper", "site", "it is the site"),
    ("paper", "crops", "it holds the catalog"),
    ("paper", "proj", "it is the project folder"),
    # Inside the store, an output's files would be hashed as the store's: each render would
    # make the other output stale, and check could never pass.
    ("site", "results/www", "it lies inside the results store"),
    ("paper", "results/generated", "it lies inside the results store"),
    ("render_cache", "results/cache", "it lies inside the results store"),
]


@pytest.mark.parametrize("key, value, words", _CLASHES)
def test_each_output_folder_refuses_what_it_must_not_replace(tmp_path, key, value, words):
    """Each folder sitegen replaces, rewrites or prunes, pointed at each path it must never
    touch, is refused by its own check, naming both. Every path lies outside the project folder
    (proj/) but the configuration, so each pairing is the only clash."""
    project = tmp_path / "proj"
    project.mkdir()
    paths = {"results": "results", "site": "site", "paper": "paper", "catalog": "crops/c.csv",
             "phantom_cache": "phantoms", "render_cache": "render"}
    paths = {k: str(tmp_path / v) for k, v in paths.items()}
    paths[key] = str(tmp_path / value)
    config = load_config(_cfg(project, "[paths]\n" + "".join(f'{k} = "{v}"\n'
                                                             for k, v in paths.items())))
    problem = {"site": config.output_problem, "paper": config.paper_problem,
               "render_cache": config.cache_problem}[key]()
    assert problem is not None and problem.startswith(f"[paths] {key} = ") and words in problem, \
        problem


def test_a_site_folder_of_the_users_own_files_is_refused(tmp_path):
    """Whatever file a folder holds (an index.html as well), without sitegen's stamp it is not a
    site sitegen wrote; a fresh clone's site/ (its README alone) is."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "README.md").write_text("the site is built here\n")
    config = load_config(_cfg(tmp_path, '[paths]\nsite = "site"\n'))
    assert config.output_problem() is None
    (site / "index.html").write_text("<p>my own page</p>\n")
    problem = config.output_problem()
    assert problem is not None and "holds files sitegen did not write" in problem
    assert "'index.html'" in problem


def test_every_mistake_of_a_configuration_is_named_at_once(tmp_path):
    """Three mistakes in three tables: one run names all three, a line each (it used to name
    the first, and the next run the second)."""
    path = tmp_path / "sitegen.toml"
    path.write_text('[paths]\ncatalogue = "crops.csv"\n\n[data]\nscale = 3\n\n'
                    '[analysis]\nsurface_sigma_vox = -1.0\n\n[analysys]\n')
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    lines = str(caught.value).splitlines()
    assert len(lines) == 4, lines
    # A slip of a known name says which one (difflib's closest, at a ratio of 0.75 or more).
    assert lines[0] == (f"{path}: unknown table '[analysys]' (known tables: "
                        + ", ".join(sitegen_config._SECTIONS) + "); did you mean '[analysis]'?")
    assert lines[1].startswith(f"{path}: unknown key 'paths.catalogue' (known keys of [paths]: ")
    assert lines[1].endswith("); did you mean 'catalog'?")
    assert lines[2].startswith(f"{path}: data.scale ")
    assert lines[3] == f"{path}: analysis.surface_sigma_vox must be a finite number > 0, got -1.0"


def test_an_unknown_key_far_from_every_known_one_suggests_none(tmp_path):
    path = tmp_path / "sitegen.toml"
    path.write_text('[site]\ntitel = "x"\ncolour = "red"\n')
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    lines = str(caught.value).splitlines()
    assert lines[0].endswith("); did you mean 'title'?") and "did you mean" not in lines[1]


def test_every_bad_value_of_one_table_is_named_not_only_the_first(tmp_path):
    """The README: 'a file with several mistakes has them all named at once, a line each'. Each
    table's validator stops at its first bad value, so three in [analysis] and two in [data]
    used to give one line each table."""
    cfg = _cfg(tmp_path, "[analysis]\nsurface_sigma_vox = -1.0\nprotrusion_sigma_nm = 0.0\n"
                         'protrusion_iterations = "publish"\n'
                         "[data]\nread_timeout_s = 0.0\necs_classes = []\n")
    with pytest.raises(ConfigError) as caught:
        load_config(cfg)
    lines = str(caught.value).splitlines()
    where = str(cfg)
    assert lines == [   # the tables in their documented order, the keys in the file's
        f"{where}: data.read_timeout_s must be a finite number > 0, got 0.0",
        f"{where}: data.ecs_classes: must name at least one label class",
        f"{where}: analysis.surface_sigma_vox must be a finite number > 0, got -1.0",
        f"{where}: analysis.protrusion_sigma_nm must be a finite number > 0, got 0.0",
        f"{where}: analysis.protrusion_iterations must be 'published' or 'calibrated', got "
        "'publish'",
    ]


def test_values_wrong_only_together_are_named_by_the_tables_own_check(tmp_path):
    """A working voxel of 200 nm is fine alone with a calibration sphere of 1000 nm, and a sphere
    of 700 nm is fine alone with the default 16 nm voxel; together the sphere is under 4 voxels."""
    cfg = _cfg(tmp_path, "[analysis]\nworking_voxel_nm = 200.0\ncalibration_radius_nm = 700.0\n")
    with pytest.raises(ConfigError, match=r"analysis\.calibration_radius_nm must be at least 4 "
                                          r"working voxels \(800 nm at working_voxel_nm = 200\), "
                                          r"got 700\.0"):
        load_config(cfg)


def test_a_clash_among_the_other_values_is_named_beside_a_bad_value(tmp_path):
    """A bad value of a table does not hide a clash between its other values: a 300 nm working
    voxel leaves fewer than 4 voxels across the default 400 nm calibration sphere, named beside
    the negative sigma (it used to appear only on the next run, once the sigma was mended)."""
    cfg = _cfg(tmp_path, "[analysis]\nworking_voxel_nm = 300.0\nsurface_sigma_vox = -1.0\n")
    with pytest.raises(ConfigError) as caught:
        load_config(cfg)
    assert str(caught.value).splitlines() == [
        f"{cfg}: analysis.surface_sigma_vox must be a finite number > 0, got -1.0",
        f"{cfg}: analysis.calibration_radius_nm must be at least 4 working voxels (1200 nm at "
        "working_voxel_nm = 300), got 400.0: lower working_voxel_nm or raise "
        "calibration_radius_nm"]


def test_the_readme_lists_every_key_of_the_tables_it_documents_with_its_default():
    """README's Configuration table is a user's reference for [paths], [data], [site] and
    [paper] (the analysis and suite keys are documented in their modules): every key of those
    tables is in it, with its default as sitegen.config has it."""
    import dataclasses
    import re
    from pathlib import Path

    from sitegen import config as config_module

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    rows = {m[1]: m[2] for m in re.finditer(r"^\| (`\[\w+\] \w+`(?:, `\[\w+\] \w+`)*) \| ([^|]*) \|",
                                             readme, re.M)}
    named = {key: default for keys, default in rows.items()
             for key in re.findall(r"`(\[\w+\] \w+)`", keys)}
    for table, cls in (("paths", config_module.PathsConfig), ("data", config_module.DataConfig),
                       ("site", config_module.SiteConfig), ("paper", config_module.PaperConfig)):
        for field in dataclasses.fields(cls):
            key = f"[{table}] {field.name}"
            assert key in named, f"README's Configuration table has no row for {key}"
            default = field.default
            if isinstance(default, Path):
                assert named[key] == f"`{default.as_posix()}`", key
            elif default == "":
                assert named[key] == "empty", key
            elif isinstance(default, (int, float)) and not isinstance(default, bool):
                assert named[key] == f"`{default:g}`", key
            elif isinstance(default, tuple):
                assert named[key] == "`[" + ", ".join(f'"{v}"' for v in default) + "]`", key
            elif table == "site":   # the title and description: the study's own words
                assert named[key] == "the study's", key
            else:
                assert named[key] == f'`"{default}"`', key
