"""The numbers the MGpi paper reports (Sanghvi et al., AAMAS 2020), for side-by-side tables.

Tables 1 and 2: two-fold cross-validated action prediction, H = 15, 30 epochs, batch
4096, on Synthetic layouts (the appendix's Synthetic tables at H = 15 equal them), T = 600.
The column the paper calls "mAP" is what the authors' ``test.py`` prints under that name:
the mean per-class recall of the arg-max prediction, this project's ``mean_recall``
(:func:`paper_value` answers for that metric, not for the true mean average precision).
"""

from __future__ import annotations

#: ``PAPER_ACTION_PREDICTION[scenario][metric][architecture] = {J: value}``.
PAPER_ACTION_PREDICTION: dict[str, dict[str, dict[str, dict[int, float]]]] = {
    "static": {
        "map": {
            "nso": {2: 0.67, 4: 0.69, 8: 0.70, 12: 0.68},
            "sso": {2: 0.76, 4: 0.76, 8: 0.76, 12: 0.76},
            "eqpool": {2: 0.87, 4: 0.86, 8: 0.85, 12: 0.85},
            "socpool": {2: 0.85, 4: 0.84, 8: 0.84, 12: 0.84},
            "mgpi": {2: 0.88, 4: 0.88, 8: 0.89, 12: 0.88},
        },
        "cross_entropy": {
            "nso": {2: 0.99, 4: 0.95, 8: 0.89, 12: 1.00},
            "sso": {2: 0.29, 4: 0.29, 8: 0.29, 12: 0.29},
            "eqpool": {2: 0.21, 4: 0.22, 8: 0.22, 12: 0.22},
            "socpool": {2: 0.21, 4: 0.22, 8: 0.22, 12: 0.25},
            "mgpi": {2: 0.20, 4: 0.21, 8: 0.20, 12: 0.21},
        },
    },
    "dynamic": {
        "map": {
            "nso": {2: 0.57, 4: 0.62, 8: 0.65, 12: 0.64},
            "sso": {2: 0.78, 4: 0.78, 8: 0.78, 12: 0.78},
            "eqpool": {2: 0.85, 4: 0.86, 8: 0.85, 12: 0.85},
            "socpool": {2: 0.85, 4: 0.85, 8: 0.86, 12: 0.85},
            "mgpi": {2: 0.87, 4: 0.87, 8: 0.88, 12: 0.88},
        },
        "cross_entropy": {
            "nso": {2: 1.24, 4: 1.12, 8: 1.05, 12: 1.07},
            "sso": {2: 0.31, 4: 0.31, 8: 0.31, 12: 0.31},
            "eqpool": {2: 0.26, 4: 0.26, 8: 0.25, 12: 0.25},
            "socpool": {2: 0.27, 4: 0.27, 8: 0.25, 12: 0.26},
            "mgpi": {2: 0.25, 4: 0.23, 8: 0.25, 12: 0.22},
        },
    },
}


def paper_value(scenario: str, metric: str, architecture: str, n_neighbours: int, history: int) -> float | None:
    """The paper's number for a cell of Tables 1/2, or ``None`` (other H, metric or J).

    ``metric`` is this project's name: ``mean_recall`` (the paper's "mAP") or ``cross_entropy``.
    """
    if history != 15:
        return None
    metric = {"mean_recall": "map", "map": None}.get(metric, metric)
    return PAPER_ACTION_PREDICTION.get(scenario, {}).get(metric, {}).get(architecture, {}).get(n_neighbours)
