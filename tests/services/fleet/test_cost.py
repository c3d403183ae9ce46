"""The throughput and cost model of §6.5 (eqs. 6.1-6.6) against the thesis's own figures."""

from __future__ import annotations

import pytest

from services.fleet.cost import (
    COBOD,
    HADRIAN_X,
    MAXIPRINTER,
    MILABOT_V1,
    MILABOT_V2,
    UNIT_COST_V2_USD,
    cell_rate_mm3_per_min,
    cost_ratio,
    ours,
    units_to_match,
)


def test_the_milabot_rates_are_eqs_6_2_and_6_3() -> None:
    assert MILABOT_V1.rate_mm3_per_min == pytest.approx(3.30e6, rel=3e-3)
    assert MILABOT_V2.rate_mm3_per_min == pytest.approx(5.36e6, rel=3e-3)
    assert MILABOT_V2.rate_mm3_per_min / MILABOT_V1.rate_mm3_per_min == pytest.approx(
        1.62, abs=0.005
    )
    per_dollar = (MILABOT_V2.rate_mm3_per_min / 1700) / (MILABOT_V1.rate_mm3_per_min / 1250)
    assert per_dollar == pytest.approx(1.19, abs=0.005)  # "1.19x the throughput per dollar"


def test_the_other_systems_rates_are_eqs_6_4_and_6_5() -> None:
    assert MAXIPRINTER.rate_mm3_per_min == pytest.approx(1.08e7)
    assert COBOD.rate_mm3_per_min == pytest.approx(1.80e8)
    assert HADRIAN_X.rate_mm3_per_min == pytest.approx(4.32e8)


@pytest.mark.parametrize(
    ("system", "units", "cheaper"), [(MAXIPRINTER, 3, 78), (COBOD, 34, 15), (HADRIAN_X, 81, 43)]
)
def test_eq_6_6_gives_the_thesis_counts_and_ratios(
    system: object, units: int, cheaper: float
) -> None:
    n, ratio = cost_ratio(system, MILABOT_V2.rate_mm3_per_min, UNIT_COST_V2_USD)  # type: ignore[arg-type]
    assert n == units and ratio == pytest.approx(cheaper)


def test_more_moves_per_cell_means_more_units() -> None:
    slow = ours(moves_per_cell=2 * 0.525)
    assert slow.rate_mm3_per_min == pytest.approx(MILABOT_V2.rate_mm3_per_min / 2)
    assert units_to_match(COBOD.rate_mm3_per_min, slow.rate_mm3_per_min) == 68
    assert units_to_match(10.0, 10.0) == 1 and units_to_match(10.0001, 10.0) == 2
    with pytest.raises(ValueError):
        cell_rate_mm3_per_min(75.0, 0.0, 9.0)
