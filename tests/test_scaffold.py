"""`sitegen new`: a project folder that builds at once, whose commented keys are true defaults."""

from __future__ import annotations

import dataclasses
import re
import shlex
import sys
import tomllib

import pytest

from sitegen.catalog import load_catalog
from sitegen.check import check
from sitegen.cli import main
from sitegen.config import load_config, parse_config
from sitegen.analysis.params import Params
from sitegen.analysis.suite import SuiteParams
from sitegen.scaffold import config_text
from sitegen.store import Store


@pytest.mark.slow
def test_a_new_project_builds_and_checks_clean_and_says_what_comes_next(tmp_path, capsys):
    """`sitegen new FOLDER` writes sitegen.toml and crops.csv; `sitegen build` with that
    configuration analyses the catalog's two phantoms (one per preparation, one region group,
    so that the region-matched table has a row) and `sitegen check` finds site, paper and store
    in agreement."""
    project = tmp_path / "my study"
    assert main(["new", str(project)]) == 0
    err = capsys.readouterr().err
    assert sorted(p.name for p in project.iterdir()) == ["crops.csv", "sitegen.toml"]
    assert f"cd '{project}' && sitegen build" in err
    config = load_config(project / "sitegen.toml")
    assert config.path("catalog") == project / "crops.csv"
    entries = list(load_catalog(config.path("catalog")))
    assert sorted(e.prep for e in entries) == ["Chemical", "Rapid HPF"]
    assert len({(e.tissue, e.region_group) for e in entries}) == 1 and entries[0].region_group
    assert all(e.is_phantom for e in entries)

    assert main(["build", "--config", str(project / "sitegen.toml")]) == 0
    # A project as it was written builds without a warning (its phantoms are of two volumes,
    # its tissue one of the study's), and the log ends by saying where to look.
    err = capsys.readouterr().err
    assert "warning" not in err
    # The serve command names this project's configuration, quoted as a shell needs it.
    config_arg = shlex.quote(str(project / "sitegen.toml"))
    assert (f"files in {project / 'site'} (open {project / 'site' / 'index.html'}, or `sitegen "
            f"serve --config {config_arg}`)") in err
    assert (project / "site" / "index.html").is_file()
    assert (project / "paper" / "generated" / "numbers.tex").is_file()
    assert sorted(Store(config.path("results")).read_per_crop()["crop"]) == ["example1",
                                                                            "example2"]
    assert check(config) == []


def test_a_folder_that_holds_a_project_already_is_left_as_it_is(tmp_path, capsys):
    """Nothing is overwritten: a folder with either file is refused, naming it, and the other
    file is not written either; a path that is a file is refused too."""
    (tmp_path / "sitegen.toml").write_text("[paths]\n", encoding="utf-8")
    assert main(["new", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"sitegen new: error: {tmp_path}: already holds sitegen.toml;" in err
    assert "(nothing was written)" in err
    assert (tmp_path / "sitegen.toml").read_text(encoding="utf-8") == "[paths]\n"
    assert not (tmp_path / "crops.csv").exists()
    afile = tmp_path / "notes.txt"
    afile.write_text("x", encoding="utf-8")
    assert main(["new", str(afile)]) == 2
    assert f"{afile}: is a file, not a folder for a new project" in capsys.readouterr().err


def test_new_writes_into_this_folder_by_default(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["new"]) == 0
    assert (tmp_path / "sitegen.toml").is_file() and (tmp_path / "crops.csv").is_file()
    # Already there: the next step is a plain `sitegen build`, no cd.
    assert "next, `sitegen build` analyses" in capsys.readouterr().err


def test_new_says_where_it_wrote_a_folder_given_with_a_tilde(tmp_path, monkeypatch, capsys):
    """'~/my-study' quoted (so that the shell leaves the ~): the project goes into $HOME, and
    the next step's cd is to that folder, not to a './~/my-study' that does not exist."""
    home, here = tmp_path / "home", tmp_path / "here"
    home.mkdir()
    here.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(here)
    assert main(["new", "~/my-study"]) == 0
    assert (home / "my-study" / "sitegen.toml").is_file() and not (here / "~").exists()
    assert f"next, `cd {home / 'my-study'} && " in capsys.readouterr().err


def test_new_names_the_command_as_it_was_called(tmp_path, monkeypatch, capsys):
    """The quick start installs the console script into .venv/bin, which is not on PATH: the
    next step names it by its path there, `sitegen` only where PATH finds that same script,
    and `python -m sitegen` where it was run so."""
    import sys

    script = tmp_path / "venv" / "bin" / "sitegen"
    script.parent.mkdir(parents=True)
    script.write_text("#!/bin/sh\n")
    script.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(script), "new", "one"])
    monkeypatch.setenv("PATH", "/nonexistent")
    assert main(["new", "one"]) == 0
    err = capsys.readouterr().err
    assert "build` analyses" in err and f"&& {script} build`" in err and f"`{script} serve`" in err
    monkeypatch.setenv("PATH", str(script.parent))
    assert main(["new", "two"]) == 0
    assert "&& sitegen build`" in capsys.readouterr().err
    monkeypatch.setattr(sys, "argv", [str(tmp_path / "sitegen" / "__main__.py"), "new", "three"])
    assert main(["new", "three"]) == 0
    assert f"&& {sys.executable} -m sitegen build`" in capsys.readouterr().err


#: A commented-out key of the template: "# key = value", maybe with a comment after it.
_COMMENTED = re.compile(r"^# ([a-z_0-9]+) = (\"[^\"]*\"|\[[^\]]*\]|-?[0-9][0-9.e+-]*|true|false)")


def test_every_key_the_template_shows_commented_out_is_a_real_key_at_its_default(tmp_path):
    """Uncommenting any one key line of the template's sitegen.toml changes nothing: each is
    a key of its table, and the value shown is its default (a template that showed a stale
    default, or a key that no longer exists, would mislead whoever uncomments it)."""
    text = config_text()
    lines = text.splitlines()
    base = parse_config(tomllib.loads(text), root=tmp_path, where="template")
    table = None
    shown = []
    for i, line in enumerate(lines):
        if line.startswith("["):
            table = line.strip("[]")
        found = _COMMENTED.match(line)
        if not found:
            continue
        shown.append((table, found.group(1)))
        edited = "\n".join(lines[:i] + [line[2:]] + lines[i + 1:])
        config = parse_config(tomllib.loads(edited), root=tmp_path, where=f"template {line!r}")
        # (The configuration records which paths a file set, for its messages; nothing else.)
        assert dataclasses.replace(config, paths_given=base.paths_given) == base, line
    # Every key of [analysis] and [suite] is shown, so a project finds each without sitegen's
    # source at hand.
    assert set(shown) == {("paths", "results"), ("paths", "site"), ("paths", "paper"),
                          ("data", "ecs_classes"), ("data", "scale"), ("site", "title"),
                          ("site", "description"), ("site", "crops_note"), ("site", "nav"),
                          *(("analysis", f.name) for f in dataclasses.fields(Params)),
                          *(("suite", f.name) for f in dataclasses.fields(SuiteParams))}
    # And all of them at once: still the defaults.
    every = "\n".join(line[2:] if _COMMENTED.match(line) else line for line in lines)
    config = parse_config(tomllib.loads(every), root=tmp_path, where="template, all keys")
    assert config.analysis == Params() and config.suite == SuiteParams()
    assert dataclasses.replace(config, paths_given=base.paths_given) == base


# Added after a mutation review of the session's changes (see the commit).
# Kills l3 (any `sitegen` on PATH taken as this one) and l6 (the script's path not quoted).

def test_new_names_its_own_script_when_path_finds_another_sitegen(tmp_path, monkeypatch, capsys):
    script = tmp_path / "my venv" / "bin" / "sitegen"     # a space: the shell needs it quoted
    other = tmp_path / "elsewhere" / "sitegen"            # another install, first on PATH
    for s in (script, other):
        s.parent.mkdir(parents=True)
        s.write_text("#!/bin/sh\n")
        s.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(script), "new", "one"])
    monkeypatch.setenv("PATH", str(other.parent))
    assert main(["new", "one"]) == 0
    err = capsys.readouterr().err
    called = shlex.quote(str(script))
    assert called.startswith("'")
    assert f"&& {called} build`" in err and f"`{called} serve`" in err, err
