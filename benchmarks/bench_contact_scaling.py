"""Benchmark: contact search and evaluation at 20,000+ slave nodes and 40+ pairs.

A grid of P block pairs (each: an upper block whose bottom face, n x n cells, is the slave surface,
pressed 0.01 mm into a lower block's top face, (n - 1) x (n - 1) cells, non-matching) with one
frictional node-to-surface pair per block pair. It times building the pairs and one full evaluation
(search on the deformed master + forces + tangent) of all of them, undeformed and after the upper
blocks have slid 0.37 mm (the k-d tree is rebuilt on the moved master every call), and checks that
every slave node found its master facet.

    python benchmarks/bench_contact_scaling.py [--pairs 12 48] [--cells 22]

Cost should grow linearly with the slave count (no all-pairs search).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from footfe.contact import ContactPair, Coulomb, Hard, Interaction, contributions_for
from footfe.contact.verification import face_triangles, two_blocks
from footfe.materials.elastic import LinearElastic
from footfe.model.model import Model, Surface
from footfe.verification.box import box_tets


def grid_model(pairs: int, cells: int) -> Model:
    cols = int(np.ceil(np.sqrt(pairs)))
    nodes, lo_t, up_t, surfaces, cps = [], [], [], {}, []
    off = 0
    for p in range(pairs):
        ox, oy = 12.0 * (p % cols), 12.0 * (p // cols)
        ln, lt = box_tets((10.0, 10.0, 2.0), (cells - 1, cells - 1, 1), origin=(ox, oy, -2.0))
        un, ut = box_tets((10.0, 10.0, 2.0), (cells, cells, 1), origin=(ox, oy, -0.01))
        lt, ut = lt + off, ut + off + len(ln)
        nodes += [ln, un]
        X = np.vstack(nodes)
        top = face_triangles(X, lt, 2, 0.0)
        bottom = face_triangles(X, ut, 2, -0.01)
        surfaces[f"LO{p}"] = Surface(f"LO{p}", top)
        surfaces[f"UP{p}"] = Surface(f"UP{p}", bottom)
        cps.append(ContactPair(f"P{p}", f"UP{p}", f"LO{p}", Interaction("I", Hard(), Coulomb(0.5))))
        lo_t.append(lt)
        up_t.append(ut)
        off += len(ln) + len(un)
    X = np.vstack(nodes)
    blocks = two_blocks(("LOWER", np.vstack(lo_t), LinearElastic(100.0, 0.3)),
                        ("UPPER", np.vstack(up_t), LinearElastic(100.0, 0.3)))
    return Model(X, blocks, surfaces=surfaces, contact_pairs=cps)


def run(pairs: int, cells: int) -> dict:
    m = grid_model(pairs, cells)
    t = time.perf_counter()
    cs = contributions_for(m)
    t_build = time.perf_counter() - t
    n_slave = sum(len(c.slave) for c in cs)
    u = np.zeros(m.n_dof)
    out = {"pairs": pairs, "slave_nodes": n_slave, "build_s": t_build}
    up = np.unique(m.solid_blocks[1].elements)
    for label, shift in (("eval_s", 0.0), ("eval_slid_s", 0.37)):
        u3 = u.reshape(-1, 3).copy()
        u3[up, 0] = shift
        uu = u3.ravel()
        for c in cs:
            c.begin_increment(np.zeros(m.n_dof))
        t = time.perf_counter()
        states = [c._evaluate(uu, True)[2] for c in cs]   # what evaluate() does, plus the nodal state
        out[label] = time.perf_counter() - t
        out[label[:-2] + "_closed"] = sum(int((s.cstatus > 0).sum()) for s in states)
        out[label[:-2] + "_found"] = sum(int(np.isfinite(s.copen).sum()) for s in states)
    out["per_slave_us"] = 1e6 * out["eval_slid_s"] / n_slave
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, nargs="+", default=[12, 48])
    ap.add_argument("--cells", type=int, default=22)
    a = ap.parse_args()
    for p in a.pairs:
        r = run(p, a.cells)
        print(f"{r['pairs']:3d} pairs, {r['slave_nodes']:6d} slave nodes: build {r['build_s']:.2f} s, "
              f"evaluate all (search + forces + tangent) {r['eval_s']:.2f} s undeformed, "
              f"{r['eval_slid_s']:.2f} s slid 0.37 mm ({r['per_slave_us']:.0f} us per slave node); "
              f"closed {r['eval_closed']} / {r['eval_slid_closed']}, projected {r['eval_found']} / {r['eval_slid_found']} of {r['slave_nodes']}")


if __name__ == "__main__":
    main()
