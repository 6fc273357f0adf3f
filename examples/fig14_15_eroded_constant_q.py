"""Figs 14-15 of Hicher (2013): eroded dense specimens under constant q.

e0 = 0.3, sigma_3 = 300 kPa, q = 300 and 400 kPa, eroded to e = 0.45 and 0.55, then p'
decreased at constant q (a rise of pore pressure). The rise Delta u at the onset of
instability (paper: 120 and 65 kPa at q = 300; 53 and 0 at q = 400).
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig14_15(jobs=JOBS)
    for name, d in data.items():
        print(
            f"{name}: fe = {100 * d['fe_eroded']:.2f} %, du at instability = {d['du_kPa']:.1f} kPa"
        )
    h.plot_fig14_15(data, OUT)
    h.write_fig14_15_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
