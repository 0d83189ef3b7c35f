"""The pinned-case study of docs/recovery.md: six steep collisions flown by each recovery law.

    python -m sitl.studies.recovery_study            # every law, perfect sensing

Each trial is a Table 5–2 attitude (roll, pitch, yaw in degrees) and speed (m/s), flown by the
full pipeline in the SITL as ``crp montecarlo`` flies it (``run_full_trial``).
"""

from __future__ import annotations

import argparse
import math

from crp_onboard.params import load_params
from sitl.studies.montecarlo import Trial, run_full_trial

# ζ from 22° to 45°: four are pinned under the thesis law, two are just below the boundary
PINNED_SET = (
    (0.0, -35.0, 0.0, 1.5),
    (0.0, -32.0, 0.0, 2.4),
    (5.0, -40.0, 20.0, 1.0),
    (-10.0, -30.0, -30.0, 2.0),
    (0.0, -45.0, 0.0, 0.8),
    (10.0, -38.0, 40.0, 2.2),
)
LAWS = ("thesis", "pinned_thrust", "release")


def run_law(law: str, trials=PINNED_SET) -> list[dict]:
    p = load_params()
    p.reorientation.law = law
    return [run_full_trial(Trial(i, *x, "full"), params=p) for i, x in enumerate(trials)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", choices=LAWS, action="append", help="[all]")
    args = ap.parse_args(argv)
    for law in args.law or LAWS:
        rows = run_law(law)
        freed = [r for r in rows if r["success"]]
        print(f"{law}: freed {len(freed)} of {len(rows)}")
        for r in rows:
            t = r["recovery_time"] if r["success"] else math.nan
            print(f"  ζ {r['zeta_deg']:5.1f}°  {r['speed']:.1f} m/s  recovered {r['success']!s:5}"
                  f"  t {t:.2f} s  height loss {r['height_loss']:.2f} m")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
