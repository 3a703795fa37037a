"""sitegen.store: the published table as a store, round trips, atomic writes, every StoreError.

Expected values come from the reference per-crop CSV, read here with the csv module (independent of
the store), never typed by hand.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sitegen import stats
from sitegen import store as store_module
from sitegen.errors import StoreError
from sitegen.schema import (EXTRA_PER_CROP_COLUMNS, PER_CROP_COLUMNS, PUBLISHED_PER_CROP_COLUMNS,
                            TABLE_COLUMNS)
from sitegen.store import Store, atomic_writer, crop_entry, validate_name

REPO = Path(__file__).resolve().parent.parent
PER_CROP_CSV = REPO / "reference" / "ecs-analysis" / "results" / "membrane_topology_per_crop.csv"


def reference_rows() -> tuple[list[str], list[dict[str, str]]]:
    with open(PER_CROP_CSV, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        return list(reader.fieldnames or []), list(reader)


@pytest.fixture
def published_store(tmp_path) -> Store:
    """A store that holds nothing but the published per-crop CSV (CRLF line endings kept)."""
    shutil.copy(PER_CROP_CSV, tmp_path / PER_CROP_CSV.name)
    return Store(tmp_path)


def write_text_csv(store: Store, text: str) -> None:
    store.root.mkdir(parents=True, exist_ok=True)
    store.per_crop_path.write_text(text, encoding="utf-8")


def published_text_with(edit) -> str:
    """The published CSV with ``edit(header, rows)`` applied, as text."""
    header, rows = reference_rows()
    header, rows = edit(header, rows)
    lines = [",".join(header)] + [",".join(row.get(c, "") for c in header) for row in rows]
    return "\n".join(lines) + "\n"


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


# ---------------------------------------------------------------------------------------------
# The published table is a store
# ---------------------------------------------------------------------------------------------

def test_folder_with_only_the_published_csv_is_a_store(published_store):
    header, rows = reference_rows()
    table = published_store.read_per_crop()
    assert list(table.columns) == header == list(PUBLISHED_PER_CROP_COLUMNS)
    assert list(table["crop"]) == [r["crop"] for r in rows]
    for row, (_, mine) in zip(rows, table.iterrows()):
        for column, text in row.items():
            kind = PUBLISHED_PER_CROP_COLUMNS[column].dtype
            expected = {"str": str, "int": int, "float": float}[kind](text)
            assert mine[column] == expected, (row["crop"], column)
    # An empty region group stays an empty string (not NaN): it means "no group".
    assert "" in set(table["region_group"])
    assert published_store.read_manifest() == {"format": 1, "crops": {}, "store": {}}
    assert published_store.list_tables() == [] and published_store.list_crops() == []


def test_per_crop_round_trip_is_bit_exact_and_keeps_extras_after_published(published_store, tmp_path):
    table = published_store.read_per_crop()
    table["mystery_score"] = np.linspace(0.1, 0.3, len(table))       # unknown extra: kept, last
    table["cell_id"] = np.arange(len(table), dtype=np.int64) + 1
    table["dataset"] = "jrc_test-1"
    table["coarse_flag"] = False
    shuffled = table[["mystery_score", "dataset", *reversed(list(PUBLISHED_PER_CROP_COLUMNS)),
                      "coarse_flag", "cell_id"]]
    store = Store(tmp_path / "out")
    store.write_per_crop(shuffled)
    back = store.read_per_crop()
    documented = [c for c in EXTRA_PER_CROP_COLUMNS if c in table.columns]
    assert list(back.columns) == [*PUBLISHED_PER_CROP_COLUMNS, *documented, "mystery_score"]
    pd.testing.assert_frame_equal(back, table[list(back.columns)], check_exact=True)


def test_upsert_replaces_and_appends_rows(published_store):
    table = published_store.read_per_crop()
    changed = table.iloc[[0]].copy()
    changed["gap_p50_nm"] = 123.5
    changed["dataset"] = "jrc_mus-cortex-3"
    new = table.iloc[[1]].copy()
    new["crop"] = "crop9999"
    merged = published_store.upsert_per_crop(pd.concat([changed, new]))
    back = published_store.read_per_crop()
    assert len(back) == len(table) + 1
    assert back.loc[back["crop"] == "crop1033", "gap_p50_nm"].item() == 123.5
    assert back.loc[back["crop"] == "crop1033", "dataset"].item() == "jrc_mus-cortex-3"
    assert back.loc[back["crop"] == "crop1034", "dataset"].item() == ""
    assert "crop9999" in set(back["crop"]) and len(merged) == len(back)
    # A replaced row keeps its place; a new crop goes last.
    assert back["crop"].tolist() == [*table["crop"], "crop9999"]


def test_rows_analysed_again_keep_their_places(published_store):
    """A --force build replaces rows one crop at a time as workers finish, in any order: the
    table keeps the order it had, whichever rows were replaced and however the build ends."""
    table = published_store.read_per_crop()
    for i in (5, 0, len(table) - 1, 2):
        published_store.upsert_per_crop(table.iloc[[i]].assign(gap_p50_nm=float(i)))
    back = published_store.read_per_crop()
    assert back["crop"].tolist() == table["crop"].tolist()
    assert back["gap_p50_nm"].iloc[[5, 0, len(table) - 1, 2]].tolist() == [5.0, 0.0,
                                                                            len(table) - 1, 2.0]
    untouched = [i for i in range(len(table)) if i not in (5, 0, len(table) - 1, 2)]
    assert back["gap_p50_nm"].iloc[untouched].tolist() == table["gap_p50_nm"].iloc[untouched].tolist()


def test_new_rows_take_their_catalog_place_whatever_order_they_finish_in(published_store):
    """Workers store each crop as it finishes; a build interrupted before its end (where it put
    the rows in the catalog's order) left them in finish order. Given the catalog's crops, each
    upsert puts the table in that order, crops the catalog does not name last by name."""
    table = published_store.read_per_crop()
    catalog = table["crop"].tolist()
    first, rest = table.iloc[:3], table.iloc[3:]
    published_store.write_per_crop(rest.iloc[::-1].reset_index(drop=True))  # out of turn
    for i in (2, 0, 1):     # and the first three finish out of turn too
        published_store.upsert_per_crop(first.iloc[[i]], order=catalog)
        held = published_store.read_per_crop()["crop"].tolist()
        assert held == [c for c in catalog if c in set(held)], held
    assert published_store.read_per_crop()["crop"].tolist() == catalog
    stray = first.iloc[[0]].assign(crop="crop0000")
    published_store.upsert_per_crop(pd.concat([stray, stray.assign(crop="aaa")]), order=catalog)
    assert published_store.read_per_crop()["crop"].tolist() == [*catalog, "aaa", "crop0000"]


def test_upsert_into_published_store_keeps_integer_and_bool_extras(published_store):
    # Published rows lack our extras; the merged table has missing values there, which must stay
    # missing (not 0, not '3.0') for int and bool columns.
    table = published_store.read_per_crop()
    row = table.iloc[[0]].copy()
    row["crop"] = "crop9999"
    row["cell_id"] = 7
    row["coarse_flag"] = True
    published_store.upsert_per_crop(row)
    text = published_store.per_crop_path.read_text()
    assert text.splitlines()[-1].endswith(",7,True")
    back = published_store.read_per_crop()
    assert str(back["cell_id"].dtype) == "Int64" and str(back["coarse_flag"].dtype) == "boolean"
    assert back["cell_id"].iloc[-1] == 7 and bool(back["coarse_flag"].iloc[-1]) is True
    assert back["cell_id"].iloc[:-1].isna().all() and back["coarse_flag"].iloc[:-1].isna().all()
    with pytest.raises(StoreError, match=r"column 'cell_id': expected integers, got 2\.5"):
        published_store.write_per_crop(back.assign(cell_id=2.5))
    flags = pd.Series([True, None, "yes"] + [False] * (len(back) - 3), dtype=object)
    with pytest.raises(StoreError, match=r"column 'coarse_flag': expected True or False, got 'yes'"):
        published_store.write_per_crop(back.assign(coarse_flag=flags))


def test_tables_round_trip_bit_exact(published_store):
    tables = stats.build_tables(published_store.read_per_crop())
    for name, table in tables.as_mapping().items():
        published_store.write_table(name, table)
    assert published_store.list_tables() == sorted(stats.TABLE_NAMES)
    for name, table in tables.as_mapping().items():
        pd.testing.assert_frame_equal(published_store.read_table(name), table, check_exact=True)


def test_suite_statistics_round_trip_bit_exact(tmp_path):
    # The wider suite's statistics table (floats, ints, text) survives the store unchanged.
    from sitegen.suite_stats import suite_stats

    results = Path(__file__).resolve().parents[1] / "reference" / "ecs-analysis" / "results"
    inputs = {f"native_{m}": pd.read_csv(results / f"native_{m}.csv").fillna({"region_group": ""})
              for m in ("volume_fraction", "sa_v")}
    table = suite_stats(inputs, scope="native")
    store = Store(tmp_path)
    store.write_tables({"suite_stats_native": table})
    assert set(table.columns) == set(TABLE_COLUMNS["suite_stats_native"])
    pd.testing.assert_frame_equal(store.read_table("suite_stats_native"), table, check_exact=True)


def test_arrays_and_bytes_round_trip(tmp_path):
    store = Store(tmp_path)
    rng = np.random.default_rng(0)
    arrays = {
        "vertices": rng.normal(size=(50, 3)) * 1e3,
        "faces": rng.integers(0, 50, size=(80, 3)),
        "curvature": rng.normal(size=50).astype(np.float32),
        "gap": np.where(rng.random(50) < 0.2, np.nan, rng.random(50)),
        "patch": rng.random(80) < 0.5,
    }
    store.write_arrays("crop1033", arrays)
    back = store.read_arrays("crop1033")
    assert set(back) == set(arrays)
    for key, value in arrays.items():
        assert back[key].dtype == value.dtype
        np.testing.assert_array_equal(back[key], value)
    glb = bytes(range(256)) * 10
    path = store.write_bytes("crop1033", "curvature.glb", glb)
    assert path == tmp_path / "crops" / "crop1033" / "curvature.glb"
    assert store.read_bytes("crop1033", "curvature.glb") == glb
    assert store.list_crops() == ["crop1033"]


def test_manifest_entries_for_crops_and_store(tmp_path):
    store = Store(tmp_path)
    entry = crop_entry(source={"url": "s3://bucket/crop1033", "fingerprint": "abc"},
                       params={"working_voxel_nm": 16.0}, code_version="0.1.0")
    store.update_manifest(crop="crop1033", entry=entry)
    store.update_manifest(key="protrusion_effective_sigma_nm", entry={"value": 27.5})
    manifest = store.read_manifest()
    assert manifest["crops"]["crop1033"] == entry
    assert manifest["store"]["protrusion_effective_sigma_nm"] == {"value": 27.5}
    assert entry["timestamp"].endswith("+00:00")
    store.write_manifest(manifest)
    assert store.read_manifest() == manifest


def test_concurrent_manifest_and_row_updates_all_land(published_store):
    # Local worker processes update the manifest and the rows at once; the locks keep every entry.
    tmp_path = published_store.root
    script = textwrap.dedent("""
        import sys
        from sitegen.store import Store
        store = Store(sys.argv[1])
        row = store.read_per_crop().iloc[[0]].copy()
        for i in range(8):
            store.update_manifest(crop=f"crop{sys.argv[2]}x{i}", entry={"i": i})
            store.upsert_per_crop(row.assign(crop=f"crop{sys.argv[2]}x{i}"))
    """)
    workers = [subprocess.Popen([sys.executable, "-c", script, str(tmp_path), str(w)],
                                env=_child_env()) for w in range(4)]
    assert [w.wait(timeout=60) for w in workers] == [0] * 4
    assert len(Store(tmp_path).read_manifest()["crops"]) == 32
    assert len(Store(tmp_path).read_per_crop()) == len(reference_rows()[1]) + 32


# ---------------------------------------------------------------------------------------------
# Interrupted writes
# ---------------------------------------------------------------------------------------------

def test_killed_csv_write_leaves_previous_file_intact(published_store):
    tables = stats.build_tables(published_store.read_per_crop())
    published_store.write_table("overall", tables.overall)
    target = published_store.table_path("overall")
    before = target.read_bytes()
    # The child writes an ever-growing file through the store's writer and says when it has begun;
    # it is killed (no cleanup can run) while the write is still going.
    script = textwrap.dedent("""
        import sys, time
        from sitegen.store import atomic_writer
        with atomic_writer(sys.argv[1], mode="w") as handle:
            handle.write("tissue,prep,n_crops\\n")
            handle.flush()
            print("writing", flush=True)
            while True:
                handle.write("Liver,Chemical,1\\n" * 4096)
                handle.flush()
                time.sleep(0.001)
    """)
    child = subprocess.Popen([sys.executable, "-c", script, str(target)], stdout=subprocess.PIPE,
                             text=True, env=_child_env())
    try:
        assert child.stdout.readline().strip() == "writing"
        time.sleep(0.2)
        assert child.poll() is None, "the child must still be writing when it is killed"
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    assert target.read_bytes() == before
    pd.testing.assert_frame_equal(published_store.read_table("overall"), tables.overall,
                                  check_exact=True)
    leftovers = published_store.temp_files()
    assert leftovers and all(p.name.startswith(".overall.csv.") for p in leftovers)
    assert leftovers[0].stat().st_size > 0
    assert published_store.list_tables() == ["overall"]      # the temp file is not a table
    assert published_store.remove_temp_files() == leftovers
    assert published_store.temp_files() == []


def test_killed_array_write_leaves_previous_arrays_intact(tmp_path):
    store = Store(tmp_path)
    old = {"vertices": np.arange(12.0).reshape(4, 3), "faces": np.array([[0, 1, 2], [1, 2, 3]])}
    store.write_arrays("crop1", old)
    before = store.crop_file("crop1", "mesh.npz").read_bytes()
    # A real store write of a large mesh (random data compresses slowly): killed as soon as its
    # temporary file has data in it.
    script = textwrap.dedent("""
        import sys
        import numpy as np
        from sitegen.store import Store
        rng = np.random.default_rng(1)
        vertices = rng.random((10_000_000, 3), dtype=np.float32)
        Store(sys.argv[1]).write_arrays("crop1", {"vertices": vertices,
                                                  "faces": np.zeros((1, 3), np.int64)})
    """)
    child = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)], env=_child_env())
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            temps = store.temp_files()
            if temps and temps[0].stat().st_size > 0:
                break
            assert child.poll() is None, "the child finished before it could be interrupted"
            time.sleep(0.005)
        else:
            pytest.fail("the child never started writing")
        assert child.poll() is None, "the child must still be writing when it is killed"
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    assert store.crop_file("crop1", "mesh.npz").read_bytes() == before
    back = store.read_arrays("crop1")
    for key, value in old.items():
        np.testing.assert_array_equal(back[key], value)
    assert store.list_crops() == ["crop1"]
    assert all(p.parent == store.crop_dir("crop1") and p.name.startswith(".mesh.npz.")
               for p in store.temp_files())


def test_failed_write_removes_its_temp_file_and_keeps_the_target(tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_writer(target, mode="w") as handle:
            handle.write("new")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.txt"]


# ---------------------------------------------------------------------------------------------
# Every StoreError
# ---------------------------------------------------------------------------------------------

def test_missing_per_crop_file(tmp_path):
    with pytest.raises(StoreError, match=r"membrane_topology_per_crop\.csv: file not found"):
        Store(tmp_path).read_per_crop()


def test_missing_published_column_is_named(tmp_path):
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(lambda h, r: ([c for c in h if c != "gap_p50_nm"], r)))
    with pytest.raises(StoreError, match=r"per_crop\.csv: missing published column 'gap_p50_nm' "
                                         r"\(1 missing\)"):
        store.read_per_crop()


def test_duplicate_crop_is_named(tmp_path):
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(lambda h, r: (h, r + r[:1])))
    with pytest.raises(StoreError, match=r"per_crop\.csv: column 'crop': duplicate crop 'crop1033'"):
        store.read_per_crop()


def test_duplicate_column_is_named(tmp_path):
    store = Store(tmp_path)
    text = published_text_with(lambda h, r: (h, r)).replace("gap_p90_nm\n", "gap_p90_nm,crop\n", 1)
    write_text_csv(store, text)
    with pytest.raises(StoreError, match=r"per_crop\.csv: column 'crop' appears twice"):
        store.read_per_crop()
    table = Store(PER_CROP_CSV.parent).read_per_crop()
    doubled = pd.concat([table, table[["crop"]]], axis=1)
    with pytest.raises(StoreError, match=r"column 'crop' appears twice"):
        store.write_per_crop(doubled)
    with pytest.raises(StoreError, match=r"overall\.csv: column 'crop' appears twice"):
        store.write_table("overall", doubled)


def _with_value(column: str, value: str):
    def edit(header, rows):
        rows = [dict(r) for r in rows]
        rows[0][column] = value
        return header, rows
    return edit


@pytest.mark.parametrize("column, value, message", [
    ("gap_p50_nm", "wide", r"column 'gap_p50_nm', crop 'crop1033': expected a number, got 'wide'"),
    ("patch_faces", "12.5", r"column 'patch_faces', crop 'crop1033': expected an integer, "
                            r"got '12\.5'"),
])
def test_bad_values_are_named(tmp_path, column, value, message):
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(_with_value(column, value)))
    with pytest.raises(StoreError, match=message):
        store.read_per_crop()


def test_bad_bool_is_named(tmp_path):
    def edit(header, rows):
        rows = [dict(r, coarse_flag="False") for r in rows]
        rows[1]["coarse_flag"] = "maybe"
        return header + ["coarse_flag"], rows
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(edit))
    with pytest.raises(StoreError, match=r"column 'coarse_flag', crop 'crop1034': "
                                         r"expected True or False, got 'maybe'"):
        store.read_per_crop()


def test_missing_values_in_float_columns_read_as_nan(tmp_path):
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(_with_value("gap_p50_nm", "")))
    assert np.isnan(store.read_per_crop()["gap_p50_nm"].iloc[0])


def test_unsafe_crop_name_in_table_is_named(tmp_path):
    store = Store(tmp_path)
    write_text_csv(store, published_text_with(_with_value("crop", "../etc")))
    with pytest.raises(StoreError, match=r"column 'crop': Invalid crop name '\.\./etc'"):
        store.read_per_crop()


@pytest.mark.parametrize("data", [b"", b"\xff\xfe\x00\x81", b'a,b\n1,2\n"open'])
def test_unreadable_csv(tmp_path, data):
    store = Store(tmp_path)
    store.per_crop_path.write_bytes(data)
    with pytest.raises(StoreError, match=r"per_crop\.csv: not a readable CSV"):
        store.read_per_crop()


def test_a_quote_left_unclosed_is_named_by_its_row_not_by_a_later_column(published_store):
    """A hand edit that opens a quote swallows the row's next fields up to the next quote
    (the store quotes values that hold commas); pandas pads the short row, and the error once
    named some later column's value ('expected a number, got ...'). The row is named, with
    its field count against the header's."""
    path = published_store.per_crop_path
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    header = lines[0].rstrip("\r\n").split(",")
    # The quote closes four fields on, where a later value's own quote would (the study's
    # table has none; sitegen's quotes its 'z,y,x' voxels): the row comes out three short.
    fields = lines[3].split(",")
    fields[1], fields[4] = '"' + fields[1], fields[4] + '"'
    lines[3] = ",".join(fields)
    path.write_text("".join(lines), encoding="utf-8")
    with pytest.raises(StoreError) as err:
        published_store.read_per_crop()
    said = str(err.value)
    # Row 3 is the file's line 4 (under the header), and its crop is the first field.
    crop = lines[3].split(",")[0]
    assert said == (f"{path}: row 3 (line 4, {crop}) has {len(header) - 3} field(s) where the "
                    f"header has {len(header)}; a quote (\") left unclosed?; put it right, or "
                    "restore the file (from version control or a backup)")


def test_missing_published_column_on_write(tmp_path):
    table = Store(PER_CROP_CSV.parent).read_per_crop().drop(columns=["anatomy"])
    with pytest.raises(StoreError, match=r"missing published column 'anatomy'"):
        Store(tmp_path).write_per_crop(table)
    assert not (tmp_path / PER_CROP_CSV.name).exists()


@pytest.mark.parametrize("name", ["", ".", "..", "../crop1", "a/b", "a\\b", ".hidden", "crop..1",
                                  "crop 1", "/abs"])
def test_unsafe_names_are_refused(tmp_path, name):
    store = Store(tmp_path)
    with pytest.raises(StoreError, match=r"Invalid crop name"):
        validate_name(name)
    with pytest.raises(StoreError, match=r"Invalid crop name"):
        store.write_bytes(name, "x.glb", b"")
    with pytest.raises(StoreError, match=r"Invalid file name"):
        store.write_bytes("crop1", name, b"")
    with pytest.raises(StoreError, match=r"Invalid table name"):
        store.table_path(name)
    assert not any(tmp_path.rglob("*"))


def test_bad_arrays_are_refused(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(StoreError, match=r"mesh\.npz: invalid array name 'per vertex'"):
        store.write_arrays("crop1", {"per vertex": np.zeros(3)})
    with pytest.raises(StoreError, match=r"mesh\.npz: array 'labels' has object dtype"):
        store.write_arrays("crop1", {"labels": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(StoreError, match=r"mesh\.npz: array 'faces' must have shape \(N, 3\), "
                                         r"got \(4,\)"):
        store.write_arrays("crop1", {"faces": np.zeros(4)})
    with pytest.raises(StoreError, match=r"Invalid array file name"):
        store.write_arrays("crop1", {}, name="../mesh")


def test_missing_or_corrupt_arrays_and_files(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(StoreError, match=r"crop1/mesh\.npz: file not found"):
        store.read_arrays("crop1")
    store.write_bytes("crop1", "mesh.npz", b"not a zip archive")
    with pytest.raises(StoreError, match=r"crop1/mesh\.npz: not a readable npz archive"):
        store.read_arrays("crop1")
    with pytest.raises(StoreError, match=r"crop1/curvature\.glb: file not found"):
        store.read_bytes("crop1", "curvature.glb")


def test_table_errors(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(StoreError, match=r"tables/overall\.csv: file not found"):
        store.read_table("overall")
    store.write_table("overall", pd.DataFrame({"tissue": ["Liver"], "prep": ["Chemical"]}))
    with pytest.raises(StoreError, match=r"overall\.csv: missing column 'n_crops' of table 'overall'"):
        store.read_table("overall")


@pytest.mark.parametrize("text, message", [
    ("{not json", r"manifest\.json: not valid JSON \(line 1, column 2"),
    ("[1, 2]", r"manifest\.json: manifest must be a JSON object, got list"),
    ('{"crops": [], "store": {}}', r"manifest\.json: manifest field 'crops' must be an object"),
    ('{"crops": {}, "store": 3}', r"manifest\.json: manifest field 'store' must be an object"),
    ('{"crops": {"crop1": 5}, "store": {}}',
     r"manifest\.json: manifest entry of crop 'crop1' must be an object"),
    ('{"crops": {"../x": {}}, "store": {}}', r"Invalid crop name '\.\./x'"),
])
def test_malformed_manifest(tmp_path, text, message):
    store = Store(tmp_path)
    store.manifest_path.write_text(text)
    with pytest.raises(StoreError, match=message):
        store.read_manifest()


def test_a_suite_table_path_refuses_a_name_that_leaves_the_store(tmp_path):
    store = Store(tmp_path)
    assert store.suite_path("native_topology") == tmp_path / "suite" / "native_topology.csv"
    with pytest.raises(StoreError, match=r"table name"):
        store.suite_path("../x")


def test_a_manifest_not_in_utf8_is_one_error(tmp_path):
    store = Store(tmp_path)
    store.manifest_path.write_bytes(b'{"crops": {}, "store": {"note": "\xe9"}}')
    with pytest.raises(StoreError, match=r"manifest\.json: not UTF-8 text \(at byte offset 33\), so "
                       r"not a manifest sitegen wrote; restore it from a backup, or move the store "
                       r"folder aside and run `sitegen build`"):
        store.read_manifest()


def test_manifest_write_errors(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(StoreError, match=r"manifest\.json: manifest is not JSON-serialisable"):
        store.write_manifest({"store": {"when": object()}})
    with pytest.raises(StoreError, match=r"manifest\.json: manifest is not JSON-serialisable"):
        store.update_manifest(key="bad", entry={"value": float("nan")})
    with pytest.raises(StoreError, match=r"update_manifest needs exactly one of crop= or key="):
        store.update_manifest(entry={})
    with pytest.raises(StoreError, match=r"update_manifest needs exactly one of crop= or key="):
        store.update_manifest(crop="crop1", key="k", entry={})
    with pytest.raises(StoreError, match=r"Invalid crop name 'a/b'"):
        store.update_manifest(crop="a/b", entry={})
    assert not store.manifest_path.exists()
    assert json.loads(json.dumps(store.read_manifest())) == {"format": 1, "crops": {}, "store": {}}


def test_written_files_get_ordinary_permissions(tmp_path):
    # mkstemp's private 0600 must not leak into the store: the built site serves these files.
    path = Store(tmp_path).write_bytes("crop1", "curvature.glb", b"glTF")
    plain = tmp_path / "plain"
    plain.write_bytes(b"")
    assert path.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777


def test_every_column_the_analysis_writes_is_documented():
    # The build's row = catalog labels + analyze_crop's stats + dataset; each name must be in the
    # schema so that the Methods page and later tools can say what it is.
    from sitegen.analysis.summary import crop_stats

    rng = np.random.default_rng(0)
    faces = np.array([[0, 1, 2], [1, 2, 3], [2, 3, 0]])
    row = crop_stats(
        cell_id=1, faces=faces, curvature=rng.normal(size=4), curvature_robust=rng.normal(size=4),
        protrusion=rng.normal(size=4), gap=rng.random(4) * 50, patch=np.ones(3, bool),
        curvature_kept=np.ones(3, bool), gap_kept=np.ones(3, bool), voxel_size_nm=(16, 16, 16),
        native_voxel_nm=(8, 8, 8), coarse=False, n_cells=3, ecs_volume_frac=0.1,
        extras={"protrusion_iterations": 12, "protrusion_iterations_rule": "published",
                "mean_edge_nm": 17.0, "edt_voxels": 1000},
    )
    names = ["crop", "tissue", "prep", "region_group", "anatomy", *row, "dataset"]
    assert [n for n in names if n not in PER_CROP_COLUMNS] == []


def test_tables_are_replaced_as_one_set(published_store):
    """A reader sees the old set of tables or the new one, never a mix of the two."""
    per_crop = published_store.read_per_crop()
    tables = stats.build_tables(per_crop).as_mapping()
    published_store.write_tables(tables)
    assert published_store.list_tables() == sorted(tables)
    # A new set without one of the old tables: the stale one does not linger.
    fewer = {k: v for k, v in tables.items() if k != "effect_sizes"}
    published_store.write_tables(fewer)
    assert published_store.list_tables() == sorted(fewer)
    assert published_store.temp_files() == []


def test_a_failed_table_set_leaves_the_previous_set(published_store, monkeypatch):
    tables = stats.build_tables(published_store.read_per_crop()).as_mapping()
    published_store.write_tables(tables)
    before = {name: published_store.table_path(name).read_bytes() for name in tables}
    calls = {"n": 0}
    real = store_module._format_csv

    def failing(df):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(df)

    monkeypatch.setattr(store_module, "_format_csv", failing)
    changed = {name: table.iloc[::-1] for name, table in tables.items()}
    with pytest.raises(OSError, match="disk full"):
        published_store.write_tables(changed)
    after = {name: published_store.table_path(name).read_bytes() for name in tables}
    assert after == before
    assert published_store.temp_files() == []


def test_an_unchanged_set_of_tables_is_not_rewritten(published_store):
    """Re-aggregating the same rows gives the same bytes: the files keep their times (a render
    made from them must not look stale to `sitegen check`); any change rewrites the set."""
    import os

    per_crop = published_store.read_per_crop()
    tables = stats.build_tables(per_crop).as_mapping()
    published_store.write_tables(tables)
    path = published_store.table_path("overall")
    old = 1_000_000_000_000_000_000
    os.utime(path, ns=(old, old))
    published_store.write_tables(tables)
    assert path.stat().st_mtime_ns == old
    changed = stats.build_tables(per_crop.iloc[1:]).as_mapping()
    published_store.write_tables(changed)
    assert path.stat().st_mtime_ns != old
    assert published_store.read_table("overall")["n_crops"].sum() == len(per_crop) - 1


def test_json_plain_makes_numpy_values_json_and_a_non_finite_float_none():
    """The store's JSON (suite rows, the manifest's measured figures) is written with
    allow_nan=False: numpy scalars become Python ones at any depth, and NaN or inf becomes None,
    which the readers take as "not measured"."""
    import json

    import numpy as np

    from sitegen.store import json_plain

    value = {"a": np.float32(0.5), "b": [np.int64(3), (np.bool_(True), np.nan)],
             "c": {"d": np.float64(np.inf), "e": "text", "f": None, "g": 2}}
    plain = json_plain(value)
    assert plain == {"a": 0.5, "b": [3, [True, None]], "c": {"d": None, "e": "text", "f": None,
                                                            "g": 2}}
    assert type(plain["b"][0]) is int and type(plain["b"][1][0]) is bool
    json.dumps(plain, allow_nan=False)   # raises on the input itself
    with pytest.raises(TypeError):
        json.dumps(value, allow_nan=False)


def test_a_write_that_fails_names_the_file_it_was_writing(tmp_path):
    """A full disk fails the write itself, whose error names no file ('[Errno 28] No space
    left on device'): the store's writer names the file, and leaves neither it nor a
    temporary file behind."""
    import errno

    from sitegen.store import atomic_writer

    target = tmp_path / "tables" / "overall.csv"
    with pytest.raises(OSError) as err:
        with atomic_writer(target, mode="w"):
            raise OSError(errno.ENOSPC, "No space left on device")
    assert err.value.errno == errno.ENOSPC
    assert str(err.value) == f"[Errno 28] No space left on device: '{target}'"
    assert list(target.parent.iterdir()) == []


def test_a_store_folder_that_may_not_be_written_is_said_so(tmp_path, monkeypatch):
    """A read-only results folder: the build's first write, its lock, is refused. The error
    says what it means for the store, and what to do, not only the lock file's errno."""
    import builtins

    store = Store(tmp_path / "results")
    (tmp_path / "results").mkdir()
    real = builtins.open

    def refuse(path, *args, **kwargs):
        if str(path).endswith(".build.lock"):
            raise PermissionError(13, "Permission denied", str(path))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", refuse)
    with pytest.raises(StoreError) as err:
        with store.exclusive():
            pass
    assert str(err.value) == (
        f"{store.root}: the results store cannot be written here (Permission denied: "
        f"{store.root / '.build.lock'}); a build writes its results there: give it a folder it "
        "may write ([paths] results, or --results)")
