"""Figs 7 and 8(b) of Hicher (2013): the DEM-like assembly of Table 2.

Intact drained triaxial (sigma_3 = 100 kPa, e0 = 0.60 = e_xi, where the preset's contact
density is given), then extraction at constant stress ratios eta = q/p' below, at and
above eta_cs = 0.72, up to f_e = 5 % or eps_a = 25 %, then drained compression of the
specimens that stabilised.
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig07_08(jobs=JOBS)
    print(f"intact: peak phi = {data['intact']['phi_peak_deg']:.1f} deg")
    for name, d in data["tests"].items():
        print(
            f"{name}: stabilised = {d['stabilised']}, fe = {100 * d['fe_end']:.2f} %, "
            f"d eps_a = {100 * d['d_eps_a'][-1]:.2f} %"
        )
    h.plot_fig07_08(data, OUT)
    h.write_fig07_08_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
