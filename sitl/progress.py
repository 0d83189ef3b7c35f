"""The progress bar of long simulation work (sweeps, campaigns, gap diagnoses): tqdm on stderr."""

from __future__ import annotations


def progress_bar(total: int, enabled: bool, desc: str, unit: str = "trial", leave: bool = True):
    """A tqdm bar over ``total`` items, or a silent one when not ``enabled``; ``leave=False``
    clears it when done (for one bar after another)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, leave=leave)
