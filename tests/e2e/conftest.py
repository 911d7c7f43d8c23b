"""The tiny run's uninterrupted reference, built once a session: the crash/resume checks compare
their resumed runs against it, and the trials-together checks start from its learned
checkpoints (`tests/conftest.py` keeps the two files on one xdist worker, so it is built once)."""

import pytest

from tests.e2e.test_crash_resume import _cmd, _run


@pytest.fixture(scope="session")
def tiny_reference(tmp_path_factory):
    """Workdir of an uninterrupted `tests.e2e.tiny_run grasp` (1 trial): priors, learned
    IAAformer and TrajGAN checkpoints, execution log, results."""
    work = tmp_path_factory.mktemp("crash") / "ref"
    r = _run(_cmd(work))
    assert r.returncode == 0, r.stderr[-3000:]
    return work
