"""Tests written from a mutation review of sitegen/store.py and sitegen/check.py.

Each test asserts a behaviour the module docstrings state (atomic writes, a table set replaced
whole, manifest updates, moving crops whole, what check reports) that the rest of the suite let
a small change of the code break unnoticed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sitegen import store as store_module
from sitegen.store import Store, atomic_writer, move_crops, settle_crops

REPO = Path(__file__).resolve().parent.parent
PER_CROP_CSV = REPO / "reference" / "ecs-analysis" / "results" / "membrane_topology_per_crop.csv"


def _published(folder: Path) -> Store:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / PER_CROP_CSV.name).write_bytes(PER_CROP_CSV.read_bytes())
    return Store(folder)


def _tables() -> dict[str, pd.DataFrame]:
    return {f"t{i}": pd.DataFrame({"k": [f"a{i}", f"b{i}"], "v": [float(i), i + 0.5]})
            for i in range(4)}


def _set_bytes(store: Store, folder: str = "tables") -> dict[str, bytes]:
    root = store.root / folder
    return {p.name: p.read_bytes() for p in sorted(root.iterdir())} if root.is_dir() else {}


# ---------------------------------------------------------------------------------------------
# atomic_writer: data on disk before the rename, the rename itself made durable
# ---------------------------------------------------------------------------------------------

def _record_fsync_and_replace(monkeypatch) -> list[tuple]:
    """Record every fsync (what it synced, and the file's size then) and every os.replace."""
    events: list[tuple] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        st = os.fstat(fd)
        events.append(("fsync", "dir" if stat.S_ISDIR(st.st_mode) else "file", st.st_size,
                       st.st_ino))
        return real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", Path(src), Path(dst)))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    return events


def test_atomic_write_syncs_the_whole_file_before_the_rename_and_the_folder_after(tmp_path,
                                                                                   monkeypatch):
    """store docstring: the temporary file 'is flushed and fsynced, then renamed over the target
    ... the folder is fsynced so the rename itself survives a crash'."""
    target = tmp_path / "sub" / "file.bin"
    data = b"x" * 100     # within the write buffer: a sync before the flush sees an empty file
    events = _record_fsync_and_replace(monkeypatch)
    with atomic_writer(target, mode="wb") as handle:
        handle.write(data)
    (i_replace,) = [i for i, e in enumerate(events) if e[0] == "replace" and e[2] == target]
    tmp_ino = target.stat().st_ino          # the renamed file is the temporary file itself
    before = [e for e in events[:i_replace] if e[0] == "fsync" and e[1] == "file"
              and e[3] == tmp_ino]
    assert before and before[-1][2] == len(data), events
    after = [e for e in events[i_replace + 1:] if e[0] == "fsync" and e[1] == "dir"
             and e[3] == target.parent.stat().st_ino]
    assert after, events


def test_atomic_write_replaces_the_file_rather_than_rewriting_it_in_place(tmp_path):
    """A reader that opened the previous file goes on reading the previous content, whole: the
    new content arrives as a new file renamed over the old name (never a torn file)."""
    target = tmp_path / "file.txt"
    target.write_text("old content\n")
    with open(target) as reader:
        with atomic_writer(target, mode="w") as handle:
            handle.write("new content, longer than the old\n")
        assert reader.read() == "old content\n"
    assert target.read_text() == "new content, longer than the old\n"


def test_an_interrupt_during_a_write_leaves_no_temporary_file(tmp_path):
    """'On an exception the temporary file is removed': a Ctrl-C (KeyboardInterrupt, not an
    Exception) included."""
    target = tmp_path / "file.txt"
    target.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_writer(target, mode="w") as handle:
            handle.write("new")
            raise KeyboardInterrupt
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


# ---------------------------------------------------------------------------------------------
# write_tables / write_suite: the whole set at once
# ---------------------------------------------------------------------------------------------

def test_a_table_set_that_fails_half_way_leaves_the_old_set_and_no_staging(tmp_path, monkeypatch):
    """A failure after some tables of the new set were written (disk full on the third) leaves
    the old set whole (never a mix of old and new tables) and no staging folder."""
    store = _published(tmp_path / "r")
    store.write_tables(_tables())
    before = _set_bytes(store)
    real = store_module.atomic_writer
    calls = {"n": 0}

    def failing(path, *, mode="wb"):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(path, mode=mode)

    monkeypatch.setattr(store_module, "atomic_writer", failing)
    new = {name: t.assign(v=t["v"] + 100) for name, t in _tables().items()}
    with pytest.raises(OSError, match="disk full"):
        store.write_tables(new)
    assert calls["n"] == 3
    assert _set_bytes(store) == before
    assert store.temp_files() == []


def test_a_table_set_whose_final_rename_fails_leaves_no_mix(tmp_path, monkeypatch):
    """A failure at the rename of the staging folder: the reader sees no half-replaced set (the
    old tables are not in tables/ next to new ones), and the staging folder is removed."""
    store = _published(tmp_path / "r")
    store.write_tables(_tables())
    real = os.replace

    def replace(src, dst):
        if Path(src).name.startswith(".tables.") and Path(dst) == store.root / "tables":
            raise OSError("rename failed")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    new = {name: t.assign(v=t["v"] + 100) for name, t in _tables().items()}
    with pytest.raises(OSError, match="rename failed"):
        store.write_tables(new)
    monkeypatch.undo()
    # Either no tables/ at all (as the docstring says) or the old set: never new tables.
    now = _set_bytes(store)
    assert all(b"100" not in data for name, data in now.items()
               if name.endswith(".csv"))   # (sources.json's digests may hold any digits)
    assert not [p for p in store.temp_files() if not p.name.startswith(".tables.old.")]


def test_a_table_set_is_synced_into_place(tmp_path, monkeypatch):
    """The store's folder is fsynced after the staging folder is renamed to tables/."""
    store = _published(tmp_path / "r")
    events = _record_fsync_and_replace(monkeypatch)
    store.write_tables(_tables())
    (i,) = [i for i, e in enumerate(events) if e[0] == "replace" and e[2] == store.root / "tables"]
    assert any(e[0] == "fsync" and e[1] == "dir" and e[3] == store.root.stat().st_ino
               for e in events[i + 1:]), events


def test_the_tables_folder_gets_ordinary_permissions(tmp_path):
    """mkdtemp's private 0700 must not leak into tables/ or suite/: the site serves them."""
    store = _published(tmp_path / "r")
    store.write_tables(_tables())
    store.write_suite({"native_sa_v": pd.DataFrame({"crop": ["crop1"], "x": [1.0]})})
    plain = tmp_path / "plain"
    plain.mkdir()
    mode = plain.stat().st_mode & 0o777
    assert (store.root / "tables").stat().st_mode & 0o777 == mode
    assert (store.root / "suite").stat().st_mode & 0o777 == mode


def test_an_unchanged_set_is_not_rewritten_beside_a_dot_file(tmp_path):
    """Dot-files in tables/ (a desktop's .DS_Store, a lock) are not tables: the same set written
    again keeps its files' times (a render made from them is not taken for stale)."""
    store = _published(tmp_path / "r")
    store.write_tables(_tables())
    (store.root / "tables" / ".DS_Store").write_bytes(b"\0")
    path = store.root / "tables" / "t0.csv"
    old = 1_000_000_000_000_000_000
    os.utime(path, ns=(old, old))
    store.write_tables(_tables())
    assert path.stat().st_mtime_ns == old


def test_a_left_over_staging_folder_is_listed_and_removed(tmp_path):
    """temp_files lists the staging folders of an interrupted write_tables too, and
    remove_temp_files removes them, content and all."""
    store = _published(tmp_path / "r")
    staging = store.root / ".tables.abc123.tmp"
    staging.mkdir()
    (staging / "overall.csv").write_text("x\n1\n")
    assert staging in store.temp_files()
    assert staging in store.remove_temp_files()
    assert not staging.exists() and store.temp_files() == []


# ---------------------------------------------------------------------------------------------
# Manifest and rows
# ---------------------------------------------------------------------------------------------

def test_update_manifest_replaces_an_earlier_entry(tmp_path):
    """'it replaces any previous one': a crop analysed again records its new inputs."""
    store = Store(tmp_path)
    store.update_manifest(crop="crop1", entry={"code_version": "old"})
    store.update_manifest(key="scale", entry={"value": 1})
    store.update_manifest(crop="crop1", entry={"code_version": "new"})
    store.update_manifest(key="scale", entry={"value": 2})
    manifest = store.read_manifest()
    assert manifest["crops"]["crop1"] == {"code_version": "new"}
    assert manifest["store"]["scale"] == {"value": 2}


def test_remove_crops_removes_row_folder_and_entry(tmp_path):
    store = _published(tmp_path / "r")
    crops = list(store.read_per_crop()["crop"])
    gone, kept = crops[0], crops[1]
    for crop in (gone, kept):
        store.write_bytes(crop, "curvature.glb", b"glTF")
        store.update_manifest(crop=crop, entry={"code_version": "v"})
    assert store.remove_crops([gone, "crop_never_there"]) == [gone]
    assert gone not in set(store.read_per_crop()["crop"])
    assert len(store.read_per_crop()) == len(crops) - 1
    assert gone not in store.read_manifest()["crops"] and kept in store.read_manifest()["crops"]
    assert store.list_crops() == [kept]


def _store_with_suite(root: Path) -> tuple[Store, list[str]]:
    store = _published(root)
    crops = sorted(store.read_per_crop()["crop"])[:3]
    store.write_suite({"native_sa_v": pd.DataFrame({"crop": crops, "sa_v": [1.5, 2.5, 3.5]})})
    for crop in crops:
        store.write_bytes(crop, "curvature.glb", crop.encode())
        store.update_manifest(crop=crop, entry={"code_version": f"v-{crop}"})
    return store, crops


def test_move_crops_moves_each_crop_whole(tmp_path):
    """Store.set_aside / move_crops: the row, the crops/<crop>/ folder, the manifest entry and
    the suite rows go to the other store, and leave this one; the other crops stay."""
    store, crops = _store_with_suite(tmp_path / "r")
    moved, stays = crops[:2], crops[2]
    n = len(store.read_per_crop())
    aside = store.set_aside
    move_crops(store, aside, moved)
    assert sorted(aside.read_per_crop()["crop"]) == moved
    assert set(store.read_per_crop()["crop"]) & set(moved) == set()
    assert len(store.read_per_crop()) == n - 2 and stays in set(store.read_per_crop()["crop"])
    assert sorted(aside.read_manifest()["crops"]) == moved
    assert aside.read_manifest()["crops"][moved[0]] == {"code_version": f"v-{moved[0]}"}
    assert sorted(store.read_manifest()["crops"]) == [stays]
    assert sorted(aside.read_suite("native_sa_v")["crop"]) == moved
    assert list(store.read_suite("native_sa_v")["crop"]) == [stays]
    assert aside.list_crops() == moved and store.list_crops() == [stays]
    assert aside.read_bytes(moved[0], "curvature.glb") == moved[0].encode()
    # And back again, whole.
    move_crops(aside, store, moved)
    assert sorted(store.read_suite("native_sa_v")["crop"]) == crops
    assert sorted(store.read_manifest()["crops"]) == crops
    assert store.list_crops() == crops and len(store.read_per_crop()) == n


def test_settle_crops_keeps_the_owners_folder(tmp_path):
    """'a crop's folder is moved to owner when owner has none, otherwise removed': the copy in
    the other store never replaces the owner's."""
    owner, other = Store(tmp_path / "owner"), Store(tmp_path / "other")
    owner.write_bytes("crop1", "curvature.glb", b"owner's")
    other.write_bytes("crop1", "curvature.glb", b"leftover")
    other.write_bytes("crop2", "curvature.glb", b"only copy")
    other.update_manifest(crop="crop1", entry={"x": 1})
    settle_crops(owner, other, ["crop1", "crop2"])
    assert owner.read_bytes("crop1", "curvature.glb") == b"owner's"
    assert owner.read_bytes("crop2", "curvature.glb") == b"only copy"
    assert other.list_crops() == [] and other.read_manifest()["crops"] == {}


def test_crop_files_readable_needs_a_readable_mesh_cells_and_suite(tmp_path):
    """A crop whose mesh archive, cells' meshes or suite rows are missing or damaged is not
    readable (the build then analyses it again, and check names it)."""
    store = Store(tmp_path)
    store.write_arrays("crop1", {"vertices": np.zeros((1, 3))})
    store.write_arrays("crop1", {}, name="cells")           # a crop of one cell: none other
    assert not store.crop_files_readable("crop1")           # no suite.json
    store.write_crop_suite("crop1", {"native_sa_v": {"sa_v": 1.0}})
    assert store.crop_files_readable("crop1")
    store.crop_file("crop1", "cells.npz").unlink()
    assert not store.crop_files_readable("crop1")           # no cells.npz
    store.write_bytes("crop1", "cells.npz", b"PK cut short")
    assert not store.crop_files_readable("crop1")           # damaged cells.npz
    store.write_arrays("crop1", {"vertices_2": np.zeros((1, 3))}, name="cells")
    assert store.crop_files_readable("crop1")
    store.write_bytes("crop1", "suite.json", b"{not json")
    assert not store.crop_files_readable("crop1")            # damaged suite rows
    store.write_crop_suite("crop1", {"native_sa_v": {"sa_v": 1.0}})
    store.write_bytes("crop1", "mesh.npz", b"PK cut short")
    assert not store.crop_files_readable("crop1")            # damaged archive


def test_an_unknown_true_false_column_reads_as_bool(tmp_path):
    """Unknown columns are typed by inference: int, float, True/False, else text."""
    store = _published(tmp_path / "r")
    table = store.read_per_crop()
    table["my_flag"] = [i % 2 == 0 for i in range(len(table))]
    table["my_count"] = np.arange(len(table))
    store.write_per_crop(table)
    back = store.read_per_crop()
    assert back["my_flag"].dtype == bool and back["my_flag"].tolist() == table["my_flag"].tolist()
    assert back["my_count"].dtype == np.int64


def test_list_crops_skips_temporary_and_unsafe_folders(tmp_path):
    store = Store(tmp_path)
    store.write_bytes("crop1", "curvature.glb", b"glTF")
    (tmp_path / "crops" / ".crop2.abc.tmp").mkdir()
    (tmp_path / "crops" / "bad..name").mkdir()
    assert store.list_crops() == ["crop1"]


# ---------------------------------------------------------------------------------------------
# Store.exclusive
# ---------------------------------------------------------------------------------------------

def test_a_second_exclusive_holder_is_refused_at_once(tmp_path):
    """'Hold the store for one writer (a build) or refuse at once', naming the holder."""
    store = Store(tmp_path / "r")
    store.root.mkdir()
    script = textwrap.dedent("""
        import sys
        from sitegen.errors import StoreError
        from sitegen.store import Store
        try:
            with Store(sys.argv[1]).exclusive():
                print("held")
        except StoreError as exc:
            print("refused:", exc)
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with store.exclusive():
        child = subprocess.run([sys.executable, "-c", script, str(store.root)], env=env,
                               capture_output=True, text=True, timeout=20)
    assert child.stdout.startswith("refused:"), (child.stdout, child.stderr)
    assert f"(process {os.getpid()})" in child.stdout


def test_an_exclusive_hold_on_a_new_folder_that_wrote_nothing_leaves_no_store(tmp_path):
    store = Store(tmp_path / "new")
    with store.exclusive():
        assert store.root.is_dir()
    assert not store.root.exists()
    kept = Store(tmp_path / "kept")
    with kept.exclusive():
        kept.update_manifest(key="k", entry={"v": 1})
    assert kept.read_manifest()["store"]["k"] == {"v": 1}


# ---------------------------------------------------------------------------------------------
# sitegen check
# ---------------------------------------------------------------------------------------------

from test_check import fresh  # noqa: E402  (the suite's own fixture: store, paper, site agree)

from sitegen.check import MAX_LINES, check  # noqa: E402
from sitegen.render.paper import NUMBERS_FILE, QUANTITIES_FILE  # noqa: E402
from sitegen.render.stamp import write_stamp  # noqa: E402


def _restamp(config, store) -> None:
    """After a deliberate change of the store: both outputs stamped as rendered from it, so that
    only the lines under test remain."""
    for what in ("site", "paper"):
        write_stamp(config.path(what), store, what=what)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """One fresh project (store, paper, site) copied for each test that edits it."""
    root = tmp_path_factory.mktemp("study")
    fresh(root, manifest=True)
    return root


@pytest.fixture
def project(study, tmp_path):
    import shutil

    from paper_support import study_config

    shutil.copytree(study, tmp_path / "p")
    store = Store(tmp_path / "p" / "results")
    config = study_config(tmp_path / "p", store)
    assert check(config) == []
    return config, store


def test_check_names_a_missing_numbers_file(project):
    config, _ = project
    numbers = config.path("paper") / NUMBERS_FILE
    numbers.unlink()
    assert (f"paper {config.path('paper')}: {NUMBERS_FILE} is missing (run `sitegen paper`)"
            in check(config))


def test_check_names_an_unreadable_quantities_file(project):
    config, _ = project
    path = config.path("paper") / QUANTITIES_FILE
    assert path.is_file()
    path.write_text("{not json", encoding="utf-8")
    assert f"paper {path}: not a readable quantities file" in check(config)


def _add_macros(config, names) -> Path:
    numbers = config.path("paper") / NUMBERS_FILE
    text = numbers.read_text(encoding="utf-8")
    numbers.write_text(text + "".join(f"\\newcommand{{\\{n}}}{{1}}\n" for n in names),
                       encoding="utf-8")
    return numbers


def _edited_numbers_line(config) -> str:
    # The hand edit of numbers.tex is itself named (the stamp records the file as written).
    return (f"paper {config.path('paper')}: 1 file(s) differ from what sitegen wrote "
            f"({NUMBERS_FILE} changed); run `sitegen build --render-only` to write them again")


def test_check_names_a_macro_that_is_no_quantity_of_the_store(project):
    config, _ = project
    numbers = _add_macros(config, ["BogusNumber"])
    assert check(config) == [
        _edited_numbers_line(config),
        f"paper {numbers}: \\BogusNumber is not a quantity of the store any more"]


def test_check_caps_each_kind_of_line_at_max_lines(project):
    """At most MAX_LINES lines per kind, the rest counted in one line; exactly MAX_LINES: all
    shown, no '... and 0 more'."""
    config, _ = project
    letters = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
    _add_macros(config, [f"Bogus{letters[i]}" for i in range(MAX_LINES)])
    lines = check(config)
    assert lines[0] == _edited_numbers_line(config)
    lines = lines[1:]
    assert len(lines) == MAX_LINES and not any("more paper numbers" in p for p in lines), lines
    _add_macros(config, ["BogusExtra"])
    lines = check(config)[1:]
    assert len(lines) == MAX_LINES + 1
    assert lines[-1] == "... and 1 more paper numbers that differ from the store"


def test_a_render_of_an_earlier_store_shows_a_few_of_its_numbers_under_its_stale_line(project):
    """Where the store changed since the outputs were rendered (their own line says so), the
    numbers that differ follow from it: a few are shown as examples and the rest counted,
    rather than MAX_LINES of each kind burying the cause; the same differences under a fresh
    stamp (nothing else to explain them) are listed up to MAX_LINES."""
    from sitegen.check import EXPLAINED_LINES

    config, store = project
    for name in store.list_tables():   # every aggregate doubled: hundreds of numbers move
        table = store.read_table(name)
        for column in table.select_dtypes("float").columns:
            table[column] = table[column] * 2
        store.write_table(name, table)
    lines = check(config)
    assert any(line.startswith(f"paper {config.path('paper')} is stale: the store changed "
                               "since it was rendered") for line in lines)
    numbers = [line for line in lines if line.startswith(f"paper {config.path('paper')}/")]
    more = [line for line in lines if line.startswith("... and ")]
    assert len(numbers) == EXPLAINED_LINES
    assert any(line.endswith("more paper numbers that differ from the store, as a render of "
                             "the store as it is would write them") for line in more)
    _restamp(config, store)
    numbers = [line for line in check(config)
               if line.startswith(f"paper {config.path('paper')}/")]
    assert len(numbers) == MAX_LINES


def test_a_key_two_rows_share_compares_with_nothing(project):
    """_store_text: 'A key that two rows share identifies neither: it compares with nothing.'"""
    config, store = project
    name = "native_sa_v"
    table = store.read_suite(name)
    row = table.iloc[[0]].copy()
    column = "sa_v_ecs_per_nm"
    from sitegen.render.format import fmt, kind_of

    shown = fmt(row[column].item(), kind_of(column))
    row[column] = row[column] * 2
    suite = {n: store.read_suite(n) for n in store.list_suite()}
    suite[name] = pd.concat([table, row], ignore_index=True)
    store.write_suite(suite)
    page = config.path("site") / "results.html"
    span = (f'<span data-table="{name}" data-key="{row["crop"].item()}" '
            f'data-column="{column}">{shown}</span>')
    page.write_text(page.read_text(encoding="utf-8").replace("</body>", span + "</body>"),
                    encoding="utf-8")
    _restamp(config, store)
    lines = [p for p in check(config) if p.startswith("site ")]
    assert lines == [f"site results.html: {name}[{row['crop'].item()}].{column} shows '{shown}', "
                     "but the store has no such value"]


def _copy_downloads(config, store) -> Path:
    """The site's downloads and meshes as the site renderer copies them."""
    import shutil

    site = config.path("site")
    (site / "tables" / "suite").mkdir(parents=True)
    shutil.copy2(store.per_crop_path, site / "tables" / "per_crop.csv")
    for name in store.list_tables():
        shutil.copy2(store.table_path(name), site / "tables" / f"{name}.csv")
    for name in store.list_suite():
        shutil.copy2(store.suite_path(name), site / "tables" / "suite" / f"{name}.csv")
    crop = store.read_per_crop()["crop"].iloc[0]
    store.write_bytes(crop, "curvature.glb", b"glTF-mesh-bytes")
    (site / "gallery" / crop).mkdir(parents=True)
    shutil.copy2(store.crop_file(crop, "curvature.glb"), site / "gallery" / crop / "curvature.glb")
    _restamp(config, store)
    return site


def test_check_compares_the_sites_copies_byte_for_byte(project):
    config, store = project
    site = _copy_downloads(config, store)
    assert check(config) == []
    # A same-size edit with the original's times: only a byte-for-byte comparison sees it, and
    # within this process, after the check above has compared the same pair (filecmp's cache,
    # keyed by size and time, once answered "the same" here).
    copy = site / "tables" / "overall.csv"
    data = bytearray(copy.read_bytes())
    i = data.index(b"Liver")
    data[i:i + 5] = b"Livex"
    copy.write_bytes(bytes(data))
    st = store.table_path("overall").stat()
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert check(config) == ["site tables/overall.csv: differs from the store's tables/overall.csv; "
                             "the site's copy must be the store's file itself"]


def test_check_names_a_missing_copy_and_a_changed_mesh(project):
    config, store = project
    site = _copy_downloads(config, store)
    (site / "tables" / "suite" / "native_sa_v.csv").unlink()
    crop = store.list_crops()[0]
    (site / "gallery" / crop / "curvature.glb").write_bytes(b"glTF-other-bytes")
    assert sorted(check(config)) == sorted([
        "site tables/suite/native_sa_v.csv: missing (the store has suite/native_sa_v.csv)",
        f"site gallery/{crop}/curvature.glb: differs from the store's crops/{crop}/curvature.glb; "
        "the site's copy must be the store's file itself"])


def _edit_entries(store, edit) -> int:
    manifest = store.read_manifest()
    for crop, entry in manifest["crops"].items():
        edit(crop, entry)
    store.write_manifest(manifest)
    return len(manifest["crops"])


def test_check_names_an_analysis_code_version_that_differs(project):
    config, store = project
    from sitegen.freshness import code_version

    n = _edit_entries(store, lambda c, e: e.update(code_version="0.0.1+analysis.old"))
    _restamp(config, store)
    lines = check(config)
    assert any(f"{n} crop(s) were computed with code_version = \"0.0.1+analysis.old\", the catalog "
               f"and configuration now give {json.dumps(code_version())}" in p for p in lines), lines


def test_check_names_a_suite_code_version_that_differs(project):
    config, store = project
    n = _edit_entries(store, lambda c, e: e.update(suite_code_version="0.0.1+suite.old"))
    _restamp(config, store)
    lines = check(config)
    assert any(f"{n} crop(s) were computed with suite_code_version = \"0.0.1+suite.old\"" in p
               for p in lines), lines


def test_check_falls_back_on_the_builds_fingerprints(project):
    """An entry whose fields all agree but whose fingerprint does not (an input the entry does
    not spell out): the build's fingerprint decides, and check names it."""
    config, store = project
    from sitegen.freshness import crop_fingerprint, suite_fingerprint

    entries = {e.crop: e for e in config.load_catalog()}
    n = _edit_entries(store, lambda c, e: e.update(
        fingerprint=crop_fingerprint(entries[c], config),
        suite_fingerprint=suite_fingerprint(entries[c], config)))
    _restamp(config, store)

    def manifest_lines():   # (recorded fingerprints also change the paper's count of imports)
        return [p for p in check(config) if p.startswith("manifest ")]

    assert manifest_lines() == []
    _edit_entries(store, lambda c, e: e.update(fingerprint="0" * 20))
    _restamp(config, store)
    lines = manifest_lines()
    # Each crop has a fingerprint of its own: one line each.
    assert len(lines) == n and all(f"1 crop(s) were computed with fingerprint = \"{'0' * 20}\""
                                   in p for p in lines), lines


def test_check_names_rows_without_a_manifest_entry(project):
    config, store = project
    manifest = store.read_manifest()
    crop = sorted(manifest["crops"])[0]
    del manifest["crops"][crop]
    store.write_manifest(manifest)
    _restamp(config, store)
    assert check(config) == [f"manifest {store.manifest_path}: no entry for 1 crop(s) ({crop})"]


def test_check_names_stale_measurement_figures(project):
    config, store = project
    params = dataclasses.asdict(config.analysis)
    old = {**params, "protrusion_sigma_nm": params["protrusion_sigma_nm"] + 1.0}
    manifest = store.read_manifest()
    # The suite's half is current (its lines are test_build's
    # test_the_suites_figures_follow_their_own_inputs).
    from sitegen.freshness import suite_code_version, suite_dict

    manifest["store"]["measurements"] = {"params": old, "code_version": "0.0.1+analysis.old",
                                         "phantoms": "old-generator", "figures": {},
                                         "suite": json.loads(json.dumps(suite_dict(config))),
                                         "suite_code_version": suite_code_version()}
    store.write_manifest(manifest)
    _restamp(config, store)
    lines = [p for p in check(config) if "measurement figures" in p]
    assert len(lines) == 3, lines
    assert "analysis.protrusion_sigma_nm" in lines[0]
    assert "by analysis code 0.0.1+analysis.old" in lines[1]
    assert "on phantoms of generator old-generator" in lines[2]


def test_check_names_a_source_that_differs(project):
    config, store = project
    n = _edit_entries(store, lambda c, e: e["source"].update(scale="s9"))
    _restamp(config, store)
    lines = [p for p in check(config) if p.startswith("manifest ")]
    assert len(lines) == 1 and f"{n} crop(s) were computed with data.scale = \"s9\"" in lines[0], lines


def test_an_empty_output_folder_is_not_rendered(project):
    """An output folder that exists but holds nothing is named as not rendered (not as a render
    that did not finish)."""
    import shutil

    config, _ = project
    site = config.path("site")
    shutil.rmtree(site)
    site.mkdir()
    assert f"site {site}: not rendered (run `sitegen build`)" in check(config)


def test_the_papers_own_identities_decide_what_a_site_number_is_compared_with(project):
    """quantities.json, not today's identities, tells which site number a macro stands for: a
    site cell whose quantity the paper was not generated with is compared with the store alone,
    so a wrong macro is named once, in the paper, not again at the site."""
    config, store = project
    path = config.path("paper") / QUANTITIES_FILE
    data = json.loads(path.read_text(encoding="utf-8"))
    column = "abs_curvature_p50_nm-1_median"
    (record,) = [q for q in data["quantities"] if q.get("table") == "overall"
                 and q.get("column") == column][:1]
    data["quantities"] = [q for q in data["quantities"] if q is not record]
    path.write_text(json.dumps(data), encoding="utf-8")
    numbers = config.path("paper") / NUMBERS_FILE
    text = numbers.read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if ln.startswith(f"\\newcommand{{\\{record['macro']}}}"))
    numbers.write_text(text.replace(line, f"\\newcommand{{\\{record['macro']}}}{{-7}}"),
                       encoding="utf-8")
    lines = check(config)
    assert [p for p in lines if p.startswith("site ")] == [], lines
    assert any(f"\\{record['macro']} is '-7', the store gives" in p for p in lines), lines


def test_check_names_a_suite_record_lacking_the_key_it_shares_with_analysis(project):
    """The suite's record without surface_sigma_vox names it as the suite's (the [analysis]
    line cannot, the key being in that record); a record of Metric 8's figures alone, with no
    figures held, says nothing of the suite."""
    config, store = project
    from sitegen.freshness import code_version, params_dict, suite_code_version, suite_dict
    from sitegen.phantoms.layout import generator_hash

    suite = json.loads(json.dumps(suite_dict(config)))
    del suite["surface_sigma_vox"]
    manifest = store.read_manifest()
    current = {"params": json.loads(json.dumps(params_dict(config))),
               "code_version": code_version(), "phantoms": generator_hash()}
    manifest["store"]["measurements"] = {**current, "figures": {}, "suite": suite,
                                         "suite_code_version": suite_code_version()}
    store.write_manifest(manifest)
    _restamp(config, store)
    lines = [p for p in check(config) if "measurement figures" in p]
    assert lines == [f"manifest {store.manifest_path}: the suite's measurement figures were "
                     f'computed with suite.surface_sigma_vox = "<absent>", the configuration now '
                     f"gives {json.dumps(config.analysis.surface_sigma_vox)}; run `sitegen "
                     "measure`"], lines
    manifest["store"]["measurements"] = dict(current)
    store.write_manifest(manifest)
    _restamp(config, store)
    assert [p for p in check(config) if "measurement figures" in p] == []
