"""Evaluate a classifier checkpoint: OOD sets and real meshes, generator's frame and moved.

    python -m experiments.classifier.evaluate --data ../shared/real_meshes --out docs/classification

Sets (generator seeds of ``experiments.ood_classification``, never used in training): ``id``
(10 base objects per class, seeds 1000 + class), ``ood`` (the seed's 50 objects with 1-6
redundant legs/handles, 2000 + class), ``ood_large`` (150 such, 3000 + class). Each with
``given`` (the generator's parts) and ``crease`` (the object as one mesh, segmented by the
recommended backend). Real meshes: every manifest entry loaded by
``experiments.real_meshes.manifest.load_entry`` (z-up, normalised; never copied), segmentation
``auto``. Frames: ``generator`` (as generated / loaded) and ``moved`` (object ``j``:
:func:`experiments.real_meshes.run.moved_frame` ``(j)``: yaw, scale 0.3-5, offset up to 20).
Writes ``results.json`` and ``results.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from experiments.classifier.presets import CLASSES
from experiments.real_meshes.presets import RealMeshConfig
from experiments.real_meshes.run import moved_frame
from repair_jax.classify import confusion_matrix
from repair_jax.classify.classifier import UNSURE_RULE, Classifier
from repair_jax.classify.part_features import moved_object
from repair_jax.data.shapes import generate_many
from repair_jax.machine import machine_description

OOD_SETS = {"id": (30, 1000, False), "ood": (50, 2000, True), "ood_large": (150, 3000, True)}


def _per_class(total: int) -> list[int]:
    base, extra = divmod(total, len(CLASSES))
    return [base + (1 if i < extra else 0) for i in range(len(CLASSES))]


def procedural_set(name: str) -> list:
    total, base, ood = OOD_SETS[name]
    return [
        o
        for ci, (c, n) in enumerate(zip(CLASSES, _per_class(total), strict=True))
        for o in generate_many(c, n, base + ci, ood=ood)
    ]


def in_frame(objects: list, frame: str) -> list:
    if frame == "generator":
        return objects
    return [moved_object(o, *moved_frame(j, RealMeshConfig())) for j, o in enumerate(objects)]


def score(classifier: Classifier, objects: list, labels: list, *, segmentation: str) -> dict:
    t = time.perf_counter()
    results = classifier.predict(objects, segmentation=segmentation)
    seconds = time.perf_counter() - t
    pred = [r.label for r in results]
    correct = np.array([p == y for p, y in zip(pred, labels, strict=True)])
    unsure = np.array([r.unsure for r in results])
    return {
        "n": len(objects),
        "accuracy": float(correct.mean()),
        "confusion": confusion_matrix(labels, pred, CLASSES).tolist(),
        "unsure": int(unsure.sum()),
        "accuracy_sure": float(correct[~unsure].mean()) if (~unsure).any() else None,
        "wrong_and_sure": int(np.sum(~correct & ~unsure)),
        "seconds": seconds,
        "objects": [
            {
                "name": getattr(o, "name", str(i)),
                "label": y,
                "predicted": r.label,
                "probability": round(r.probabilities[r.label], 4),
                "unsure": r.unsure,
                "segments": int(r.segments.max()) + 1,
            }
            for i, (o, y, r) in enumerate(zip(objects, labels, results, strict=True))
        ],
    }


def real_objects(data_dir: str) -> list:
    from experiments.real_meshes.manifest import load_entry, read_manifest

    return [load_entry(e)[0] for e in read_manifest(data_dir)]


def evaluate(classifier: Classifier, data_dir: str | None, log=print) -> dict:
    out = {"procedural": {}, "real": {}}
    for name in OOD_SETS:
        objs = procedural_set(name)
        labels = [o.label for o in objs]
        for seg in ("given", "crease"):
            for frame in ("generator", "moved"):
                r = score(classifier, in_frame(objs, frame), labels, segmentation=seg)
                out["procedural"][f"{name}|{seg}|{frame}"] = r
                log(f"  {name} {seg} {frame}: {100 * r['accuracy']:.1f}% ({r['seconds']:.0f} s)")
    if data_dir is not None:
        objs = real_objects(data_dir)
        labels = [o.label for o in objs]
        for frame in ("generator", "moved"):
            r = score(classifier, in_frame(objs, frame), labels, segmentation="auto")
            out["real"][f"real|auto|{frame}"] = r
            log(f"  real auto {frame}: {100 * r['accuracy']:.1f}%")
    return out


def _table(rows: dict) -> list[str]:
    lines = [
        "| set | segmentation | frame | objects | accuracy | unsure | accuracy when sure | "
        "wrong and sure | confusion (rows true chair/table/mug) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, r in rows.items():
        s, seg, frame = key.split("|")
        sure = "-" if r["accuracy_sure"] is None else f"{100 * r['accuracy_sure']:.1f}%"
        lines.append(
            f"| {s} | {seg} | {frame} | {r['n']} | {100 * r['accuracy']:.1f}% | {r['unsure']} | "
            f"{sure} | {r['wrong_and_sure']} | {r['confusion']} |"
        )
    return lines


def experiment_best(path: str = "docs/ood_classification/results.json") -> dict:
    """The OOD experiment's best graph method per (segmentation, set): ``{"gt|ood": (name,
    mean accuracy)}`` (mean over its seeds; every method but the global SVM)."""
    if not os.path.isfile(path):
        return {}
    with open(path) as f:
        acc = json.load(f)["accuracy"]
    best = {}
    for seg, descs in acc.items():
        for desc, methods in descs.items():
            for method, sets in methods.items():
                for set_name, values in sets.items():
                    key, value = f"{seg}|{set_name}", float(np.mean(values))
                    if method != "global_svm" and value > best.get(key, ("", -1.0))[1]:
                        best[key] = (f"{desc}/{method}", value)
    return best


def _targets(report: dict) -> list[str]:
    """The issue's targets against the measurements (keys shown with ``/``: ``|`` would split
    a table cell)."""
    lines = ["| target | measured | met |", "|---|---|---|"]
    for key, r in report["real"].items():
        acc = 100 * r["accuracy"]
        lines.append(
            f"| real meshes >= 95% ({key}) | {acc:.1f}% | {'yes' if acc >= 95 else 'no'} |"
        )
    for ours, theirs in (
        ("ood|given", "gt|ood"),
        ("ood_large|given", "gt|ood_large"),
        ("ood|crease", "coacd|ood"),
    ):
        if theirs not in report["experiment_best"]:
            continue
        name, best = report["experiment_best"][theirs]
        for frame in ("generator", "moved"):
            acc = 100 * report["procedural"][f"{ours}|{frame}"]["accuracy"]
            ok = acc >= 100 * best - 2
            lines.append(
                f"| {ours.replace('|', '/')} {frame} within 2 points of the experiment's best on "
                f"{theirs.replace('|', '/')} "
                f"({name} {100 * best:.1f}%) | {acc:.1f}% | {'yes' if ok else 'no'} |"
            )
    return lines


def write_report(report: dict, out: str) -> None:
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(report, f, indent=1)
    lines = [
        "# The shipped classifier: OOD sets and real meshes",
        "",
        f"Command: `{report['command']}`  ",
        f"Machine: {report['machine']}  ",
        f"Checkpoint: `{report['checkpoint']}` (made by `{report['made_by']}`); wall time "
        f"{report['seconds']:.0f} s.",
        "",
        "Frames: `generator` = as generated (procedural) or as loaded (real meshes: z-up, "
        "normalised); `moved` = object j turned by a random yaw about z, scaled log-uniformly in "
        "0.3-5 and shifted up to 20 (`experiments.real_meshes.run.moved_frame(j)`, as in "
        "`docs/real_meshes`). Segmentation: "
        "`given` = the generator's parts; `crease` = the object as one mesh, segmented by the "
        "recommended backend; `auto` (real meshes) = the loaded parts when two or more, else the "
        "recommended backend, and CoACD where that leaves one segment "
        "(`part_features.ONE_SEGMENT_FALLBACK`).",
        "",
        f"Unsure: {UNSURE_RULE} (threshold {report['unsure_below']}).",
        "",
        "## Targets of issue 15",
        "",
        "The experiment's best: `docs/ood_classification/results.json` (mean over its seeds; "
        "its `coacd` rows against our `crease` one-mesh rows, the backend now recommended).",
        "",
        *_targets(report),
        "",
        "## Procedural sets (generator seeds of the OOD experiment; never trained on)",
        "",
        *_table(report["procedural"]),
        "",
        "## Real meshes",
        "",
        *_table(report["real"]),
        "",
    ]
    for key, r in report["real"].items():
        lines += [
            f"### {key.replace('|', ' / ')}",
            "",
            "| object | class | predicted | p | unsure | segments |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {o['name']} | {o['label']} | {o['predicted']} | {o['probability']:.3f} | "
            f"{'yes' if o['unsure'] else ''} | {o['segments']} |"
            for o in r["objects"]
        ]
        lines.append("")
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write("\n".join(lines))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m experiments.classifier.evaluate")
    parser.add_argument("--checkpoint", default=None, help="folder or shipped name (default)")
    parser.add_argument("--data", default=None, help="a real-mesh folder with manifest.json")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    t = time.perf_counter()
    clf = Classifier.from_pretrained(args.checkpoint, batch_size=64)
    report = evaluate(clf, args.data)
    command = (
        "python -m experiments.classifier.evaluate"
        + (f" --checkpoint {args.checkpoint}" if args.checkpoint else "")
        + (f" --data {args.data}" if args.data else "")
        + f" --out {args.out}"
    )
    report.update(
        experiment_best=experiment_best(),
        command=command,
        machine=machine_description(),
        checkpoint=args.checkpoint or "default",
        made_by=clf.config.get("command", "?"),
        unsure_below=clf.unsure_below,
        seconds=time.perf_counter() - t,
    )
    write_report(report, args.out)


if __name__ == "__main__":
    main()
