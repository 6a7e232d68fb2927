"""The peer linker for `mcam track`: trackpy (Crocker-Grier linking, as labs use it) run on
the same detections `mcam track` found (its `detections.csv`), written as a tracks table in
`mcam track`'s columns so that `mcam evaluate` scores it exactly as it scores mcam's own.

    python3 track_peer.py DETECTIONS.csv OUT.csv SEARCH_MM MEMORY

SEARCH_MM is trackpy's `search_range` (mm: the positions are in mm), MEMORY the frames a
particle may vanish and keep its identity. Headings keep each detection's own sign (trackpy
links positions only); every other measured column is carried through unchanged.
"""

import sys

import pandas as pd
import trackpy as tp

COLUMNS = [
    "frame", "time_s", "track", "x_mm", "y_mm", "head_x_mm", "head_y_mm", "head_height_mm",
    "heading_deg", "elevation_deg", "vergence_deg", "area_mm2", "length_mm", "confidence",
    "at_edge", "coasting",
]


def main(detections, out, search_mm, memory):
    tp.quiet()
    det = pd.read_csv(detections)
    linked = tp.link(det, search_range=search_mm, memory=memory,
                     pos_columns=["x_mm", "y_mm"], t_column="frame")
    linked = linked.rename(columns={"particle": "track"})
    linked["coasting"] = False
    linked = linked.sort_values(["frame", "track"])
    for b in ("at_edge", "coasting"):
        linked[b] = linked[b].map({True: "true", False: "false"})
    linked[COLUMNS].to_csv(out, index=False, na_rep="NaN")
    print(f"trackpy {tp.__version__}: {linked['track'].nunique()} tracks, {len(linked)} rows")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]))
