"""Chapter 4 reconstructions: the experiment tables load and are checked, and our model
re-simulates the thesis's Navi (Appendix A) and Spiri (Table 4–2) trials as the thesis did."""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import statistics

import pytest

from sitl.studies import reconstruct as rec

NAVI_FILE = rec.DATA_FILES["navi"]
SPIRI_FILE = rec.DATA_FILES["spiri"]

# Per-trial tolerances, ours against the thesis's own simulation of the same trial (same
# contact model, §2; same approach and switch to position control, §4.2.3). Over all 22 Navi
# trials we measure |Δδ_init| ≤ 3.1 mm (N-2) and |Δduration| ≤ 5.9 ms (N-22); the limits leave
# about a millimetre and two camera frames of margin. 4 mm is 1.6% of Navi's 250 mm bumper
# diameter and a third of the thesis's own simulation-minus-experiment gap (12 mm, §4.2.4);
# 8 ms is four frames of the 500 FPS top-view camera that measured the experiment (§4.2.2).
DELTA_TOL = 0.004  # m
DURATION_TOL = 0.008  # s


@pytest.fixture(scope="module")
def navi_rows():
    return rec.reconstruct("navi", jobs=1, progress=False)  # ~1 s for all 22


@pytest.fixture(scope="module")
def spiri_rows():
    return rec.reconstruct("spiri", jobs=1, progress=False)  # 14 runs, < 1 s


# --- data files ---------------------------------------------------------------------------


def test_navi_table_loads_with_22_plausible_trials():
    rows = rec.load_experiments("navi")
    assert [r["trial"] for r in rows] == [f"N-{i}" for i in range(1, 23)]
    for r in rows:
        assert 0.5 <= r["speed_m_s"] <= 2.0 and abs(r["psi_deg"]) <= 25.0
        # §4.2.4: the thesis's model over-estimates both deflection and duration in every trial
        assert r["sim_delta_init_m"] > r["exp_delta_init_m"] > 0.0
        assert r["sim_duration_s"] > r["exp_duration_s"] > 0.0
        assert r["exp_category"] == r["sim_category"] == "TS"  # §4.2.4: TS throughout
    # Table 4–2 splits the sets by the sign of ζ; the largest inclination is 11° (§4.2.4)
    assert all(r["zeta_deg"] < 0 for r in rows[:7]) and all(r["zeta_deg"] > 0 for r in rows[7:])
    assert max(r["zeta_deg"] for r in rows) == pytest.approx(10.7)


def test_navi_table_matches_table_4_3_statistics():
    """The reading decisions (N-9's ζ = 0.4°, N-8's 0.090 s) reproduce Table 4–3's set means."""
    rows = rec.load_experiments("navi")
    second = rows[7:]
    assert statistics.mean(r["zeta_deg"] for r in second) == pytest.approx(5.9, abs=0.05)
    assert statistics.stdev(r["zeta_deg"] for r in second) == pytest.approx(2.4, abs=0.05)
    assert statistics.mean(r["sim_duration_s"] for r in second) == pytest.approx(0.086, abs=5e-4)
    assert statistics.mean(r["exp_delta_init_m"] for r in rows[:7]) == pytest.approx(
        0.016, abs=5e-4
    )
    # §4.2.4: durations over-estimated by 0.032 s on average over all 22 trials
    gap = statistics.mean(r["sim_duration_s"] - r["exp_duration_s"] for r in rows)
    assert gap == pytest.approx(0.032, abs=5e-4)


def test_spiri_table_loads_with_7_plausible_trials():
    rows = rec.load_experiments("spiri")
    assert [r["trial"] for r in rows] == [f"S-{i}" for i in range(1, 8)]
    for r in rows:
        assert 0.0 < r["zeta_deg"] < 25.0 and 0.5 <= r["speed_m_s"] <= 3.0
        assert r["exp_category"] == r["sim_category"] in ("TS", "TB")
        assert r["correspondence_s"] >= 0.2
    assert [r["exp_category"] for r in rows] == ["TS"] * 4 + ["TB"] * 3


def _bad_copy(tmp_path, source, edit):
    lines = source.read_text(encoding="utf-8").splitlines()
    header_at = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    lines = edit(lines, header_at)
    path = tmp_path / source.name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _replace_cell(lines, header_at, row, column, value):
    header = lines[header_at].split(",")
    i = header_at + 1 + row
    cells = next(csv.reader([lines[i]]))
    cells[header.index(column)] = value
    out = list(lines)
    out[i] = ",".join(f'"{c}"' if "," in c or '"' in c else c for c in cells)
    return out, i + 1  # 1-based line number


def test_missing_column_is_named(tmp_path):
    def drop_psi(lines, h):
        out = []
        for i, s in enumerate(lines):
            if i >= h:
                cells = next(csv.reader([s]))
                del cells[5]  # psi_deg
                s = ",".join(f'"{c}"' if "," in c or '"' in c else c for c in cells)
            out.append(s)
        return out

    path = _bad_copy(tmp_path, NAVI_FILE, drop_psi)
    with pytest.raises(ValueError, match=r"navi_appendix_a\.csv.*header.*missing column.*psi_deg"):
        rec.load_experiments("navi", path)


@pytest.mark.parametrize(
    ("vehicle", "row", "column", "value", "message"),
    [
        ("navi", 2, "exp_delta_init_m", "0.0l58", r"'0\.0l58' is not a number"),
        ("navi", 21, "zeta_deg", "95", r"95 is outside \[-45, 45\]"),
        ("navi", 0, "sim_category", "ST", r"category 'ST' is not one of"),
        ("spiri", 4, "speed_m_s", "", r"empty cell"),
        ("spiri", 1, "trial", "S-1", r"repeated trial id"),
    ],
)
def test_bad_cell_names_file_line_trial_and_column(tmp_path, vehicle, row, column, value, message):
    source = rec.DATA_FILES[vehicle]
    line_no = {}

    def edit(lines, h):
        out, line_no["n"] = _replace_cell(lines, h, row, column, value)
        return out

    path = _bad_copy(tmp_path, source, edit)
    with pytest.raises(ValueError) as err:
        rec.load_experiments(vehicle, path)
    text = str(err.value)
    assert source.name in text and f"line {line_no['n']}" in text
    assert f"column {column}" in text
    assert re.search(message, text), text


def test_unknown_vehicle_and_trial_are_errors():
    with pytest.raises(ValueError, match="unknown vehicle 'navy'"):
        rec.load_experiments("navy")
    with pytest.raises(ValueError, match="unknown navi trial"):
        rec.reconstruct("navi", jobs=1, progress=False, trials=["N-99"])


# --- Navi: ours against the thesis's simulation -------------------------------------------


@pytest.mark.parametrize("trial", ["N-2", "N-11", "N-22"])
def test_navi_trial_matches_thesis_simulation(trial):
    """N-2: ζ < 0 and our largest δ gap; N-11: the thesis's Figure 4–3 example; N-22: the largest
    ζ, shortest contact and our largest duration gap."""
    (r,) = rec.reconstruct("navi", jobs=1, progress=False, trials=[trial])
    assert r["ours_zeta_at_contact_deg"] == pytest.approx(r["zeta_deg"], abs=0.1)
    # start-state thrust bleeds a little speed over the 1 mm gap; well within ±0.05 m/s
    assert r["ours_speed_at_contact_m_s"] == pytest.approx(r["speed_m_s"], abs=0.01)
    assert abs(r["diff_delta_vs_thesis_m"]) <= DELTA_TOL
    assert abs(r["diff_duration_vs_thesis_s"]) <= DURATION_TOL
    assert r["ours_category"] == r["thesis_category"] == "TS"


def test_navi_all_trials_agree_with_thesis_simulation(navi_rows):
    assert len(navi_rows) == 22
    for r in navi_rows:
        assert abs(r["diff_delta_vs_thesis_m"]) <= DELTA_TOL, r["trial"]
        assert abs(r["diff_duration_vs_thesis_s"]) <= DURATION_TOL, r["trial"]
        # like the thesis's model, ours over-estimates both against the experiment (§4.2.4)
        assert r["diff_delta_vs_exp_m"] > 0.0 and r["diff_duration_vs_exp_s"] > 0.0
    s = rec.summary(navi_rows)
    # measured: mean |Δ| 1.3 mm and 2.1 ms against the thesis's simulation
    assert s["delta_ours_vs_thesis_m"]["mean_abs"] < 0.002
    assert s["duration_ours_vs_thesis_s"]["mean_abs"] < 0.003
    # the thesis's offsets from experiment, +0.012 m and +0.032 s (§4.2.4); ours +12.5 mm, +31 ms
    assert s["delta_ours_vs_exp_m"]["mean"] == pytest.approx(0.012, abs=0.002)
    assert s["duration_ours_vs_exp_s"]["mean"] == pytest.approx(0.032, abs=0.003)
    # TS throughout needs the 0.8 m target depth (see NAVI_TARGET_DEPTH)
    assert s["category_ours_eq_thesis"] == 22


# --- Spiri: categories with and without the power-off -------------------------------------


def test_spiri_power_off_turns_every_trial_toward_the_wall(spiri_rows):
    """§4.1.5: only TS and TB occurred, because the impacted motors lost thrust. Ours: with the
    power-off every trial flips toward the wall and the three fast, steep trials (S-5..S-7) are
    TB as in the thesis; without it the first five stay level. Which of TS or TB the four mild
    trials give depends on the lost per-motor decay rates, so it is not asserted."""
    s = rec.summary(spiri_rows)
    assert s["toward_shutoff"] == s["toward_thesis"] == 7
    assert s["toward_no_shutoff"] < s["toward_shutoff"]
    by_id = {r["trial"]: r for r in spiri_rows}
    for t in ("S-5", "S-6", "S-7"):
        assert by_id[t]["ours_category_shutoff"] == by_id[t]["thesis_category"] == "TB"
    for t in ("S-1", "S-2", "S-3", "S-4", "S-5"):
        assert by_id[t]["ours_category_no_shutoff"] == "L"
    # the power-off only acts after first contact: the fore bumpers make it in every trial
    assert all(set(r["ours_first_contact_bumpers"]) <= {"1", "4"} for r in spiri_rows)
    assert s["shutoff_eq_thesis"] > s["no_shutoff_eq_thesis"]


# --- command ------------------------------------------------------------------------------


def test_run_prints_tables_and_writes_csv_and_json(tmp_path, capsys):
    from bridge.cli import build_parser

    parser = build_parser()
    files = ["--csv", str(tmp_path / "r.csv"), "--json", str(tmp_path / "r.json")]
    args = parser.parse_args(
        ["reconstruct", "--vehicle", "spiri", "--jobs", "2", "--quiet", *files]
    )
    assert rec.run(args) == 0
    out = capsys.readouterr().out
    assert "| S-7 |" in out and "with shut-off" in out
    with (tmp_path / "r.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 7 and rows[0]["vehicle"] == "spiri"
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["spiri"]["summary"]["trials"] == 7
    assert math.isfinite(doc["spiri"]["trials"][0]["ours_delta_init_m"])


def test_run_rejects_bad_jobs():
    args = argparse.Namespace(vehicle="navi", jobs=0, csv=None, json=None, quiet=True)
    with pytest.raises(ValueError, match="--jobs must be at least 1"):
        rec.run(args)


def test_table_has_one_line_per_trial(navi_rows):
    text = rec.table(navi_rows, "navi")
    assert len(text.splitlines()) == 2 + 22 and "| N-11 |" in text
