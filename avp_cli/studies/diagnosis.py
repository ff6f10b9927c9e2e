"""Why the paper's planner gains on some objects and not on others: what its single estimated observation sees.

The paper's criterion scores candidate a by the entropy bound after Ô(a), the features predicted with
probability ≥ 0.5. When Ô(a) is empty the estimated posterior is the belief itself, so every candidate with
an empty Ô(a) gets the same score and the choice among them falls to the revisit penalty and the index
order — a sweep around the ring, no better than random. `diagnose` replays the paper-planned trials of a
config (`benchmark.recorded_histories`) and measures, at every step:

* the predicted detection probabilities p_f(a) of every candidate and feature (their histogram);
* the share of candidates whose Ô(a) is empty, and the share of steps at which all of them are;
* the share of candidates whose Ô(a) equals the most common Ô(a) of that step;
* the share of steps at which the paper's choice is the expected-entropy criterion's choice.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion
from avp_cli.planning.gmm_entropy import GmmEntropyCriterion, padded, predicted_detection_probability
from avp_cli.studies.benchmark import PAPER, recorded_histories


@dataclass(frozen=True)
class Diagnosis:
    config: str
    steps: int
    probabilities: np.ndarray  # (steps · V · F,) predicted detection probabilities
    share_empty: float  # candidates with Ô(a) = ∅
    share_all_empty: float  # steps at which every candidate has Ô(a) = ∅
    share_identical: float  # candidates whose Ô(a) is the step's most common one
    share_same_choice: float  # steps at which the paper and the expected entropy choose the same viewpoint


def diagnose(setup, n_steps: int = 200) -> Diagnosis:
    """Replay ≥ `n_steps` steps of paper-planned trials of `setup` and measure the above."""
    paper, expected = (
        GmmEntropyCriterion(cap=setup.config.filter.max_components),
        ExpectedEntropyCriterion(cap=setup.config.filter.max_components),
    )
    penalty = setup.config.planner.revisit_penalty
    probs, empty, all_empty, identical, same = [], [], [], [], []
    for _, history in recorded_histories(setup, n_steps):
        est = setup.estimator(PAPER)
        visits = np.zeros(setup.config.n_viewpoints)
        for viewpoint, detected in history:
            est.update(viewpoint, detected)
            visits[viewpoint] += 1
            p, _ = predicted_detection_probability(*padded(est.belief), est.table)  # (V, F)
            seen = p >= 0.5
            probs.append(p.ravel())
            none = ~seen.any(1)
            empty.append(none.mean())
            all_empty.append(float(none.all()))
            identical.append(Counter(map(bytes, np.packbits(seen, axis=1))).most_common(1)[0][1] / len(seen))
            a = int(np.argmin(paper.scores(est) + penalty * visits))
            b = int(np.argmin(expected.scores(est) + penalty * visits))
            same.append(float(a == b))
    return Diagnosis(
        setup.config.name,
        len(empty),
        np.concatenate(probs),
        float(np.mean(empty)),
        float(np.mean(all_empty)),
        float(np.mean(identical)),
        float(np.mean(same)),
    )


def save(diagnoses: list[Diagnosis], path) -> None:
    """Write diagnoses to one .npz (`load` reads them back), so that a figure can be redrawn without replaying."""
    arrays: dict[str, Any] = {}  # arrays (Any: numpy's stubs would match a key to `allow_pickle`)
    for i, d in enumerate(diagnoses):
        arrays[f"{i}_config"] = np.array(d.config)
        arrays[f"{i}_probabilities"] = d.probabilities
        arrays[f"{i}_scalars"] = np.array(
            [d.steps, d.share_empty, d.share_all_empty, d.share_identical, d.share_same_choice]
        )
    np.savez_compressed(path, **arrays)


def load(path) -> list[Diagnosis]:
    """The diagnoses `save` wrote, in their order."""
    with np.load(path) as z:
        n = len([k for k in z.files if k.endswith("_config")])
        out = []
        for i in range(n):
            steps, *shares = z[f"{i}_scalars"]
            out.append(Diagnosis(str(z[f"{i}_config"]), int(steps), z[f"{i}_probabilities"], *map(float, shares)))
    return out


def figure(diagnoses: list[Diagnosis], ratios: dict[str, float], path) -> None:
    """One PNG: the predicted-probability histogram of each config (left) and, per config, the share of
    candidates with an empty Ô(a) against the paper planner's views ratio to random (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    bins = np.linspace(0, 1, 41)
    for d in diagnoses:
        left.hist(d.probabilities, bins=bins, density=True, histtype="step", lw=1.4, label=d.config)
    left.axvline(0.5, color="k", ls="--", lw=1)
    left.text(0.51, left.get_ylim()[1] * 0.92, "Ô(a) threshold", fontsize=8)
    left.set(
        xlabel="predicted detection probability p_f(a) (all candidates, features, steps)",
        ylabel="density",
        title="What the paper's planner predicts",
    )
    left.legend(fontsize=7)
    for d in diagnoses:
        if d.config in ratios:
            right.scatter(d.share_empty, ratios[d.config], s=30)
            right.annotate(
                d.config, (d.share_empty, ratios[d.config]), fontsize=7, xytext=(4, 3), textcoords="offset points"
            )
    right.axhline(1.0, color="k", lw=0.8, ls=":")
    right.set(
        xlabel="share of candidates with an empty Ô(a) (same score: the prior's)",
        ylabel="paper planner's views / random's",
        title="No predicted feature, no preference",
    )
    fig.savefig(path, dpi=120)
    plt.close(fig)
