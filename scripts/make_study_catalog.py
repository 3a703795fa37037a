"""Derive content/crops_study.csv, the catalog of the study's 55 crops, and the geometry record of
study/results/manifest.json, from its published data.

Inputs (copied into the project with their provenance, reference/ecs-analysis/PROVENANCE.md):
- results/membrane_topology_per_crop.csv: the 55 analysed crops with tissue, prep, region group
  and anatomy, as the published per-crop table has them;
- dataset_crop_manifest.csv: which CellMap dataset each crop belongs to, and the anatomy of
  the two crops whose anatomy the per-crop table leaves blank (crop1116, crop1141: Cortex Rapid
  HPF), from its anatomical_region column (anatomy is a label, which no number depends on);
- results/native_*.csv, results/matched_*.csv: the study's wider metric suite per crop (SPEC
  section 2), copied into study/results/suite/ under the same names, as imported rows;
- docs/membranes/manifest_inspect.json: the study's inspection record of each crop (translation,
  working-grid shape, cell ids, analysed cell), written into the study store's manifest as its
  imported geometry, so that the offline study site's Neuroglancer links centre on each crop,
  select its cells and highlight the one analysed; and its per-crop statistics that the
  published table leaves out (sitegen.inspection), added to the store's per-crop rows.

Last, it measures the pipeline's own figures into the store (``sitegen measure``: the noise floor,
the thin-feature bias and the effective protrusion scale, on phantoms at the study's parameters),
so that the study's Methods page can quote them. They are kept with the analysis code's version:
after a change to sitegen/analysis/ or sitegen/io.py, run
``.venv/bin/sitegen measure --config content/study.toml`` (a test says when it is due).

Each crop's source is its ground-truth group in the public CellMap bucket. Run from the repository
root: ``python scripts/make_study_catalog.py``.
"""

import csv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "reference" / "ecs-analysis"
BUCKET = "s3://janelia-cosem-datasets"
#: The card note of a crop whose labels the study's manifest marks as still to be exported.
PENDING_NOTE = ("the study's crop manifest marks this crop's labels as still to be exported: "
                "CellMap may not publish them yet, so the label layers of its Neuroglancer "
                "view can be empty.")


def main() -> None:
    with open(REF / "dataset_crop_manifest.csv", newline="", encoding="utf-8") as fh:
        manifest = {row["crop"]: row for row in csv.DictReader(fh)}
    with open(REF / "results" / "membrane_topology_per_crop.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out = ROOT / "content" / "crops_study.csv"
    with open(out, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["crop", "dataset", "tissue", "prep", "region_group", "anatomy", "source",
                         "note"])
        for row in rows:
            crop, dataset = row["crop"], manifest[row["crop"]]["dataset"]
            source = f"{BUCKET}/{dataset}/{dataset}.zarr/recon-1/labels/groundtruth/{crop}"
            anatomy = row["anatomy"] or manifest[crop]["anatomical_region"]
            # The manifest's label_export_pending: the study measured these crops from its own
            # copies, and the source above (so the crop's Neuroglancer link) may not hold them yet.
            note = (PENDING_NOTE if manifest[crop]["label_export_pending"].strip().lower() == "yes"
                    else "")
            writer.writerow([crop, dataset, row["tissue"], row["prep"], row["region_group"],
                             anatomy, source, note])
    print(f"wrote {out} ({len(rows)} crops)")

    import json

    from sitegen.render.neuroglancer import IMPORTED_GEOMETRY, imported_geometry, study_ecs_classes
    from sitegen.store import Store

    records = json.loads((REF / "docs" / "membranes" / "manifest_inspect.json").read_text("utf-8"))
    with open(REF / "results" / "native_volume_fraction.csv", newline="", encoding="utf-8") as fh:
        classes = study_ecs_classes(csv.DictReader(fh))
    store = Store(ROOT / "study" / "results")
    store.update_manifest(key=IMPORTED_GEOMETRY, entry=imported_geometry(
        records, ecs_classes=classes,
        provenance="reference/ecs-analysis/docs/membranes/manifest_inspect.json (the study's "
                   "inspection manifest; see reference/ecs-analysis/PROVENANCE.md), with the ECS "
                   "classes of results/native_volume_fraction.csv (bm where ecs_bm_voxels > 0)"))
    print(f"wrote {store.manifest_path} (imported geometry of {len(records)} crops)")

    # The per-crop statistics the same record holds and the published table leaves out (the
    # analysed cell, the whole mesh's faces, the ECS-facing fraction, the gap channel's faces
    # and colour range): added to the store's rows as the study's own values.
    from sitegen.inspection import INSPECTION_COLUMNS, with_inspection

    store.write_per_crop(with_inspection(store.read_per_crop(), records))
    print(f"added {', '.join(INSPECTION_COLUMNS)} to {store.per_crop_path}")

    # The study's published per-tissue tables, kept beside the recomputed ones so that the site
    # can say row by row how they compare (sitegen.store.PUBLISHED_FILES).
    import shutil

    from sitegen.store import PUBLISHED_DIR, PUBLISHED_FILES

    folder = store.root / PUBLISHED_DIR
    folder.mkdir(exist_ok=True)
    for file in PUBLISHED_FILES.values():
        shutil.copyfile(REF / "results" / file, folder / file)
        print(f"copied {file} into {folder}")

    # The study's wider metric suite per crop: imported rows of the store's suite tables, from
    # which the build recomputes the statistics (and compares them with stats_native.csv above).
    from sitegen.schema import SUITE_COLUMNS, SUITE_SCOPES

    suite = store.root / "suite"
    suite.mkdir(exist_ok=True)
    for name in SUITE_COLUMNS:
        if name.split("_", 1)[0] in SUITE_SCOPES and (REF / "results" / f"{name}.csv").is_file():
            shutil.copyfile(REF / "results" / f"{name}.csv", suite / f"{name}.csv")
            print(f"copied {name}.csv into {suite}")

    from sitegen.build import measure
    from sitegen.config import load_config

    measure(load_config(ROOT / "content" / "study.toml"))


if __name__ == "__main__":
    main()
