"""Fig 3 of Hicher (2013): drained triaxial tests on the Table 1 soil.

Dense (e0 = 0.30) and loose (e0 = 0.45) specimens, isotropically consolidated to 300 kPa
and sheared at constant sigma_3: the dense one dilates, peaks and softens; the loose one
contracts and hardens towards the critical state (q/p' -> 1.2).

Run: ``python examples/fig03_drained_triaxial.py [OUT_DIR]`` (default ``out/``).
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig03(jobs=JOBS)
    for name, d in data.items():
        print(
            f"{name}: peak q = {d['q_peak_kPa']:.0f} kPa at eps_a = {100 * d['eps_a_peak']:.1f} %, "
            f"q/p' at {100 * d['eps_a_end']:.0f} % = {d['eta_end']:.3f}"
        )
    h.plot_fig03(data, OUT)
    h.write_fig03_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
