"""The reward-ranking diagnostic against hand-counted answers."""

from experiments.reward_auc import main, reward_ranking


def _rec(trial, kind, reward, success):
    return {"trial": trial, "kind": kind, "reward": reward, "success": success}


def test_reward_ranking_counts_by_hand(tmp_path, capsys):
    recs = [
        _rec(0, "policy", 0.1, False),
        _rec(0, "candidate", 0.9, True),
        _rec(0, "candidate", 0.5, False),
        _rec(0, "candidate", None, False),  # refused by the safety checks: not scored
        # trial 1: the best-rewarded candidate fails; pairs (success, failure): (0.4 > 0.2) yes,
        # (0.4 > 0.8) no -> AUC 0.5
        _rec(1, "candidate", 0.8, False),
        _rec(1, "candidate", 0.4, True),
        _rec(1, "candidate", 0.2, False),
        _rec(2, "candidate", 0.3, True),  # one outcome only: no AUC, still a top candidate
        _rec(3, "candidate", 0.1, False),  # nothing succeeds: no reward could have helped
    ]
    m = reward_ranking(recs)
    assert m["auc"] == (1.0 + 0.5) / 2 and m["auc_trials"] == 2
    assert (m["top_candidate_success"], m["trials_with_candidates"]) == (2, 4)
    assert m["trials_with_success"] == 3
    assert m["candidate_success"] == 3 / 7 and m["executions"] == 9
    assert main([str(tmp_path / "missing.jsonl")]) == 2
    assert "missing.jsonl" in capsys.readouterr().err


def test_scripted_auc_by_hand_and_cli_edges(capsys):
    import numpy as np

    from experiments.reward_auc import VARIANTS, _name, auc_within_and_pooled, scripted_markdown

    y = [np.array([1, 0, 0]), np.array([1, 1, 0]), np.array([0, 0, 0])]  # layout 3: one outcome
    r = [np.array([0.9, 0.5, 0.1]), np.array([0.2, 0.6, 0.4]), np.array([0.3, 0.2, 0.1])]
    m = auc_within_and_pooled(y, r)
    # layout 1: 2/2 pairs; layout 2: (0.2 > 0.4) no, (0.6 > 0.4) yes -> 0.5
    assert m["within"] == 0.75 and m["layouts"] == 2
    # pooled: successes 0.9, 0.2, 0.6 against failures 0.5, 0.1, 0.4, 0.3, 0.2, 0.1
    wins = sum(
        (s > f) + 0.5 * (s == f) for s in (0.9, 0.2, 0.6) for f in (0.5, 0.1, 0.4, 0.3, 0.2, 0.1)
    )
    assert m["pooled"] == wins / 18
    row = {"task": "grasp", "layouts": 3, "success_by_execution": {"replay": 1.0, "reference": 0.5}}
    row.update({_name(*v): m for v in VARIANTS})
    md = scripted_markdown([row])
    assert md.splitlines()[-1].startswith("| grasp | 3 (2) | 1.00, 0.50 | 0.75 (")
    assert main(["--scripted", "juggle"]) == 2
    assert "unknown task 'juggle'; valid tasks: grasp" in capsys.readouterr().err
