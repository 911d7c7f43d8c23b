"""The reward-ranking diagnostic against hand-counted answers."""

from experiments.reward_auc import main, reward_ranking


def _rec(trial, kind, reward, success):
    return {"trial": trial, "kind": kind, "reward": reward, "success": success}


def test_reward_ranking_counts_by_hand(tmp_path, capsys):
    recs = [
        _rec(0, "policy", 0.1, False), _rec(0, "candidate", 0.9, True), _rec(0, "candidate", 0.5, False),
        _rec(0, "candidate", None, False),  # refused by the safety checks: not scored
        # trial 1: the best-rewarded candidate fails; pairs (success, failure): (0.4 > 0.2) yes,
        # (0.4 > 0.8) no -> AUC 0.5
        _rec(1, "candidate", 0.8, False), _rec(1, "candidate", 0.4, True), _rec(1, "candidate", 0.2, False),
        _rec(2, "candidate", 0.3, True),  # one outcome only: no AUC, still a top candidate
    ]  # fmt: skip
    m = reward_ranking(recs)
    assert m["auc"] == (1.0 + 0.5) / 2 and m["auc_trials"] == 2
    assert (m["top_candidate_success"], m["trials_with_candidates"]) == (2, 3)
    assert m["candidate_success"] == 3 / 6 and m["executions"] == 8
    assert main([str(tmp_path / "missing.jsonl")]) == 2
    assert "missing.jsonl" in capsys.readouterr().err
