"""Figs 4-5 of Hicher (2013): erosion at constant stress.

Dense (Fig 4) and loose (Fig 5) specimens sheared to several deviatoric stresses, then
eroded at constant external stress until f_e = 20 %, eps_a = 25 % or the plastic limit.
The erosion-induced strains grow with the eroded fraction and with the stress level; at
low stress they stay below 1 % up to f_e = 12 %.
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig04_05(jobs=JOBS)
    for name, d in data.items():
        print(
            f"{name}: eta = {d['eta']:.2f}, d eps_a at fe = 12 %: {100 * d['d_eps_a_fe12']:.3f} %, "
            f"end fe = {100 * d['fe_end']:.1f} % ({d['ended']})"
        )
    h.plot_fig04_05(data, OUT)
    h.write_fig04_05_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
