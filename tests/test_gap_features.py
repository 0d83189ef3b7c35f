"""Features-only gap diagnosis on the thesis's Appendix A (Navi): where, which effect."""

from __future__ import annotations

from sitl.gap.features import _sign_test, diagnose


def test_sign_test():
    import numpy as np

    assert _sign_test(np.ones(10)) < 0.01  # ten of ten positive: systematic
    assert _sign_test(np.array([1, -1] * 5, dtype=float)) == 1.0


def test_appendix_a_gap_is_systematic_and_a_stiffer_contact_explains_it():
    rep = diagnose("navi", jobs=2, limit=8,
                   candidates=("contact stiffness k (×)", "restitution e"))  # fmt: skip
    w = rep["where"]
    # the thesis's §4.2.4 finding, found again: simulation deflects more and longer, every trial
    assert w["delta_init"]["mean_residual"] > 0.005 and w["delta_init"]["sign_test_p"] < 0.01
    assert w["first_contact_duration"]["mean_residual"] > 0.015
    best, other = rep["ranking"]
    assert best["effect"] == "contact stiffness k (×)" and best["shrink"] >= 0.5
    k = best["params"]["k_contact"]
    assert k["value"] > k["nominal"]  # stiffer than Table 3-1
    # fitted continuously, inside its physical bounds, with its jackknife spread over folds
    assert k["at_bound"] is None and k["folds_at_bound"] == 0
    assert k["bounds"][0] < k["fitted"] < k["bounds"][1] and 0.0 <= k["std"] < k["fitted"]
    assert k["folds"][0] <= k["fitted"] <= k["folds"][1]
    assert other["shrink"] < 0.5
    assert rep["verdict"] == "contact stiffness k (×)"


def test_spiri_categories_name_the_rotor_shutoff():
    """Thesis §4.1.4: without the ESC power-off our Spiri does not flip toward the wall as the
    experiments did; the diagnosis must name the shut-off, and agree once it is added."""
    from sitl.gap.features import diagnose_spiri

    rep = diagnose_spiri(jobs=2)
    assert rep["ranking"][0]["heldout_gap_before"] > 0.5  # most trials disagree without it
    best = rep["ranking"][0]
    assert rep["verdict"] == "rotor shut-off after contact" and best["shrink"] >= 0.5
    assert all(r["shrink"] < best["shrink"] for r in rep["ranking"][1:])
