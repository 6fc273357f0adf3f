"""Figs 10-13 of Hicher (2013): constant-q tests on intact specimens.

Fig 10: loose e0 = 0.6 at q = 300 kPa, volume against p' with the onset of d2W <= 0.
Fig 11: onsets for e0 = 0.40 ... 0.60 and their lines through the origin (slope rises as e
falls). Figs 12-13: dense e0 = 0.3, no instability, failure at the plastic limit above the
critical state line. Also the smallest e0 at which instability precedes the plastic limit.
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig10_13(jobs=JOBS)
    for e0, ln in data["lines"].items():
        print(f"e0 = {e0}: instability line q/p' = {ln['slope']:.3f} ({len(ln['p'])} points)")
    print(f"plastic-limit line (e0 = 0.3): q/p' = {data['limit_slope']:.3f}")
    print(f"smallest e0 with instability before the plastic limit: {data['e_min_instability']}")
    h.plot_fig10_13(data, OUT)
    h.write_fig10_13_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
