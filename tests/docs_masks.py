"""Stand-in arm masks for the docs' walkthroughs (the synthetic recordings have no annotations).

``python tests/docs_masks.py DATASET FOLDER`` writes ``FOLDER/<sample_id>.png`` for every sample: a
50 px band from the visible fingertip down to the bottom edge, all-zero ("no arm") on every 10th
frame and where the fingertip is not in view. The same as the snippet in docs/curation-labels.md.
"""

import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

if __name__ == "__main__":
    out = Path(sys.argv[2])
    out.mkdir(exist_ok=True)
    for r in pd.read_parquet(Path(sys.argv[1]) / "samples.parquet").itertuples():
        m = np.zeros((r.height, r.width), np.uint8)
        if r.in_view and r.frame_index % 10:
            u, v = int(r.u_px), int(r.v_px)
            m[max(v, 0):, max(u - 25, 0):max(u + 25, 0)] = 255
        cv2.imwrite(str(out / f"{r.sample_id}.png"), m)
