"""A seeded, realistic-looking occupancy probability map for the benchmark and the snapshots.

A room with walls and boxes as a sonar map looks part-way through a mission: a known region
around the robot's path (free cells with noise, walls and boxes occupied with soft edges) and
untouched unknown cells (exactly 0.5) further away.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def room_probability_grid(rows: int, cols: int, seed: int = 0) -> npt.NDArray[np.float32]:
    """(rows, cols) float32 probabilities, row = y with row 0 at the bottom."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:rows, 0:cols]
    occupied = np.zeros((rows, cols), dtype=bool)
    margin = 3
    occupied[margin, margin:-margin] = occupied[-margin - 1, margin:-margin] = True
    occupied[margin:-margin, margin] = occupied[margin:-margin, -margin - 1] = True
    for _ in range(8):  # boxes
        h = int(rng.integers(3, max(4, rows // 6)))
        w = int(rng.integers(3, max(4, cols // 8)))
        r = int(rng.integers(margin + 2, max(margin + 3, rows - h - margin - 2)))
        c = int(rng.integers(margin + 2, max(margin + 3, cols - w - margin - 2)))
        occupied[r : r + h, c] = occupied[r : r + h, c + w - 1] = True
        occupied[r, c : c + w] = occupied[r + h - 1, c : c + w] = True
    # Seen region: an irregular blob, as if swept from a path across the room.
    cy, cx = rows * 0.45, cols * 0.4
    radius = min(rows, cols) * (0.55 + 0.1 * np.sin(np.arctan2(yy - cy, xx - cx) * 5))
    seen = (xx - cx) ** 2 / 1.8 + (yy - cy) ** 2 < radius**2
    free_p = np.clip(0.12 + rng.normal(0.0, 0.08, (rows, cols)), 0.01, 0.49)
    occ_p = np.clip(0.88 + rng.normal(0.0, 0.08, (rows, cols)), 0.51, 0.99)
    p = np.full((rows, cols), 0.5, dtype=np.float32)
    p[seen] = free_p[seen]
    p[seen & occupied] = occ_p[seen & occupied]
    # Speckle: single misread cells, as the sonar's wide cone produces.
    speckle = seen & (rng.random((rows, cols)) < 0.02)
    p[speckle] = rng.uniform(0.3, 0.75, int(speckle.sum()))
    return p.astype(np.float32)
