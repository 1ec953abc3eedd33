#!/usr/bin/env python3
"""Writes the large site of issue #23 for scripts/bench-commands.sh (seeded, no deps).

A 100 m x 100 m grid of 5 m cells; WALLS closed 4 m x 0.2 m wall outlines on
chosen cell edges (1 m door gaps), each cut into PIECES collinear outlines
(4 segments each: 500 walls = 2,000 segments); 60 reflector columns (100 mm);
STATIONS tasks at poses inside the cells, building the walls in order (about
WALLS/STATIONS per task), a 0.17 deg 360 deg lidar. The same layout as
benches/visibility.rs (not the same random draws).

usage: bench_site.py OUT_DIR [--walls 500] [--pieces 1] [--stations 300] [--seed 2020]
writes OUT_DIR/site.dxf and OUT_DIR/tasks.toml
"""
import argparse
import os
import random

CELL, CELLS = 5.0, 20


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--walls", type=int, default=500)
    ap.add_argument("--pieces", type=int, default=1)
    ap.add_argument("--stations", type=int, default=300)
    ap.add_argument("--seed", type=int, default=2020)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    edges = [(i, j, h) for i in range(CELLS + 1) for j in range(CELLS) for h in (True, False)]
    rng.shuffle(edges)
    assert a.walls <= len(edges), f"at most {len(edges)} walls"
    dxf = ["0\nSECTION\n2\nHEADER\n9\n$ACADVER\n1\nAC1015\n9\n$INSUNITS\n70\n6\n0\nENDSEC\n",
           "0\nSECTION\n2\nENTITIES\n"]
    handle = [0x1000]

    def next_handle():
        handle[0] += 1
        return f"{handle[0]:X}"

    walls = []  # handles, in build order
    for (i, j, horizontal) in edges[: a.walls]:
        line, start = i * CELL, j * CELL + 0.5
        step = 4.0 / a.pieces
        for p in range(a.pieces):
            lo, hi = start + p * step, start + (p + 1) * step
            if horizontal:
                pts = [(lo, line - 0.1), (hi, line - 0.1), (hi, line + 0.1), (lo, line + 0.1)]
            else:
                pts = [(line - 0.1, lo), (line + 0.1, lo), (line + 0.1, hi), (line - 0.1, hi)]
            h = next_handle()
            walls.append(h)
            dxf.append(f"0\nLWPOLYLINE\n5\n{h}\n8\nWALLS\n90\n4\n70\n1\n")
            dxf.extend(f"10\n{x:.4f}\n20\n{y:.4f}\n" for x, y in pts)

    def in_cell():
        ci, cj = rng.randrange(CELLS), rng.randrange(CELLS)
        return ((ci + 0.5) * CELL + rng.uniform(-1.5, 1.5), (cj + 0.5) * CELL + rng.uniform(-1.5, 1.5))

    for k in range(60):
        x, y = in_cell()
        dxf.append(f"0\nCIRCLE\n5\n{next_handle()}\n8\nREFLECTORS\n10\n{x:.4f}\n20\n{y:.4f}\n30\n0\n40\n0.05\n")
    dxf.append("0\nENDSEC\n0\nEOF\n")

    toml = ['[plan]\nfile = "site.dxf"\n\n[layers]\nwalls = ["WALLS"]\nreflectors = ["REFLECTORS"]\n',
            "\n[lidar]\nangular_resolution_deg = 0.17\n"]
    n = a.stations
    for k in range(n):
        x, y = in_cell()
        heading = rng.uniform(-178.0, 178.0)
        build = walls[k * len(walls) // n:(k + 1) * len(walls) // n]
        toml.append(f'\n[[task]]\nid = "T{k}"\npose = {{ x = {x:.4f}, y = {y:.4f}, heading_deg = {heading:.3f} }}\n')
        if build:
            toml.append("build = [" + ", ".join(f'"{h}"' for h in build) + "]\n")
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "site.dxf"), "w") as f:
        f.write("".join(dxf))
    with open(os.path.join(a.out, "tasks.toml"), "w") as f:
        f.write("".join(toml))


if __name__ == "__main__":
    main()
