# ruff: noqa: E402, B905, E501, UP031
import sys
import warnings

warnings.filterwarnings("ignore")
import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.repair.inference import Repairer

label, n, ck, seed0, f = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
d = np.load(f)
succ, res, sec, seg, TB, QB = d["succ"], d["res"], d["sec"], d["seg"], d["TB"], d["QB"]
K = succ.shape[1]
B = Repairer.from_pretrained(ck, frame="given").budgets
exs = [
    repair.make_repair_example(shapes.generate(label, seed0 + i), seed0 + i, budgets=B)
    for i in range(n)
]
batch = repair.stack(exs)
PHI = jnp.radians(jnp.arange(0, 180, 2.0))


@jax.jit
def sym_score(pts, pm, km, c, t, q):
    # pts [P,N,3]; t [K,P,3]
    rep = jax.vmap(lambda tt, qq: geometry.apply_pose_about(pts, c, tt, qq))(t, q)  # [K,P,N,3]
    w = (pm & km[:, None])[:, :32].reshape(-1)
    rep = rep[:, :, :32].reshape(rep.shape[0], -1, 3)

    def one(x):
        cen = jnp.sum(x * w[:, None], 0) / jnp.sum(w)

        def per_phi(phi):
            nrm = jnp.array([jnp.cos(phi), jnp.sin(phi), 0.0])
            y = x - 2 * ((x - cen) @ nrm)[:, None] * nrm
            d2 = jnp.sum((x[:, None] - y[None]) ** 2, -1)
            d2 = jnp.where(w[None, :], d2, 1e9)
            a = jnp.min(d2, 1)
            return jnp.sum(a * w) / jnp.sum(w)

        return jnp.min(jax.lax.map(per_phi, PHI))

    return jax.lax.map(one, rep)


sym = np.zeros((n, K))
for i in range(n):
    sym[i] = np.asarray(
        sym_score(
            jnp.asarray(batch.points[i]),
            jnp.asarray(batch.point_mask[i]),
            jnp.asarray(batch.part_mask[i]),
            jnp.asarray(batch.centers[i]),
            jnp.asarray(TB[i], jnp.float32),
            jnp.asarray(QB[i], jnp.float32),
        )
    )
np.save(f.replace(".npz", "_sym.npy"), sym)
r = lambda p: succ[np.arange(n), p].mean().round(3)
print(
    "oracle",
    succ.max(1).mean().round(3),
    "res+sec",
    r((res + sec).argmin(1)),
    "sym",
    r(sym.argmin(1)),
)
for lam in (0.1, 0.3, 1, 3, 10, 30):
    print("res+sec+%g sym" % lam, r((res + sec + lam * sym).argmin(1)))
# normalized rank combos
rk = lambda a: np.argsort(np.argsort(a, 1), 1)
print("rank sum", r((rk(res + sec) + rk(sym)).argmin(1)))
