"""Fig 9 of Hicher (2013): Mohr-Coulomb envelopes before and after particle extraction.

The friction angle sin(phi) = (s1 - s3)/(s1 + s3) at the largest stress ratio of the intact
Table 2 specimen (its peak), and of the stabilised eroded specimens in their drained
compression after 5 % extraction (paper: 24.1 deg -> 19.3 deg).
"""

import os
import sys
from pathlib import Path

from suffusion.reproduce import hicher2013 as h

OUT = Path(sys.argv[1] if len(sys.argv) > 1 else "out")
OUT.mkdir(parents=True, exist_ok=True)
JOBS = os.cpu_count() or 1


def main() -> None:
    data = h.fig09(jobs=JOBS)
    print(
        f"phi intact = {data['phi_intact_deg']:.2f} deg, eroded = {data['phi_eroded_deg']:.2f} deg"
    )
    h.plot_fig09(data, OUT)
    h.write_fig09_csv(data, OUT)
    print(f"figures and CSV in {OUT}/")


if __name__ == "__main__":
    main()
