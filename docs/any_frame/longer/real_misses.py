# ruff: noqa
"""Per damaged example of the real chairs: the damaged part (points in its slot), its part
Chamfer before -> after repair, whether it was placed, the part the repair moved, and the
residual rotation (Kabsch of the repaired part onto its place; meaningless for a part symmetric
about an axis) and mean offset left. Loaded frame, one motion, the checkpoint's inference (as ``experiments.real_meshes``). Prints numbers
only (no geometry of the meshes).

    PYTHONPATH=. python docs/any_frame/longer/real_misses.py CHAIRS NAME[,NAME] SEEDS [CHECKPOINT]

CHAIRS: the development set's chairs linked with their manifest entries.
"""

import sys

import jax.numpy as jnp
import numpy as np

from experiments.real_meshes import manifest as manifest_lib, run as rm
from repair_jax import Repairer, geometry, losses, repair
from repair_jax.metrics import PART_CD_THRESHOLD


def main():
    data, names, seeds = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
    ck = sys.argv[4] if len(sys.argv) > 4 else "chairs"
    rep = Repairer.from_pretrained(ck, moved_parts="one")  # as experiments.real_meshes
    dmg = rm.checkpoint_damage(rep)
    print("damage", dmg)
    for e in manifest_lib.read_manifest(data):
        if e.name not in names:
            continue
        obj, _, _ = manifest_lib.load_entry(e)
        exs = [
            repair.make_repair_example(obj, s, budgets=rep.budgets, segmentation="gt", damage=dmg)
            for s in range(seeds)
        ]
        b = repair.stack(exs)
        t, q = rm.predict(rep, b)
        who = rm.attribution(b, t, q)  # the damaged and the moved segment per example
        rp = geometry.apply_pose_about(jnp.asarray(b.points), jnp.asarray(b.centers), t, q)
        pm = jnp.asarray(b.point_mask & b.part_mask[..., None])
        print(e.name, "parts", obj.num_parts)
        for i, k in enumerate(who["damaged_segment"]):
            if k is None:  # the damage moved no point past the tolerance
                continue
            P, T, R, m = b.points[i, k], b.target[i, k], rp[i, k], pm[i, k]
            before = float(losses.chamfer_distance(P, T, m, m))
            after = float(losses.chamfer_distance(R, T, m, m))
            t_res, q_res = geometry.kabsch(R, T, m)  # what the repair left, about R's centroid
            ang = float(np.degrees(geometry.quat_angle(q_res, jnp.array([1.0, 0, 0, 0]))))
            mean = lambda x: np.asarray(x)[np.asarray(m)].mean(0)  # noqa: E731
            print(
                f"  seed {i:2d} part {k} n={int(m.sum()):3d} cd {before:.4f}->{after:.4f} "
                f"{'OK ' if after < PART_CD_THRESHOLD else 'MISS'} moved={who['moved_segment'][i]} "
                f"dmg_off={np.round(mean(T) - mean(P), 3)} resid_off={np.round(mean(T) - mean(R), 3)} "
                f"resid_rot={ang:.1f}"
            )


if __name__ == "__main__":
    main()
