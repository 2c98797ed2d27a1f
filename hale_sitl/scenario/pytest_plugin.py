"""pytest plugin (entry point ``pytest11``): the ``replay`` fixture.

In a user's own test suite::

    def test_my_gust(replay):
        assert replay("scenarios/my_gust.toml").passed

``replay(path, out_dir=None)`` flies the scenario in lockstep
(:func:`hale_sitl.scenario.replay.replay_scenario`), writes its folder under
pytest's temporary directory (or ``out_dir``) and returns its summary
(``summary.json`` as a :class:`ReplaySummary`: a dict with attribute access,
``.passed``, ``.as_expected``, ``.criteria``, ``.measured``, ``.log_dir``).
A bad scenario file raises :class:`hale_sitl.scenario.ScenarioError` (one
line: file, key, why).  Option ``--replay-out DIR`` keeps the folders there.
"""

from __future__ import annotations

from pathlib import Path

import pytest


class ReplaySummary(dict):
    """A replay's summary.json; keys also as attributes."""

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def failing(self) -> list[str]:
        return [c["name"] for c in self.get("criteria", []) if not c["passed"]]


def pytest_addoption(parser):
    group = parser.getgroup("hale-sitl")
    group.addoption("--replay-out", default=None, metavar="DIR",
                    help="hale-sitl replay fixture: keep the scenario folders here (default: pytest's tmp dir)")


@pytest.fixture
def replay(request, tmp_path_factory):
    """Replay a scenario file and return its summary (see the module docstring)."""
    from hale_sitl.scenario.replay import replay_scenario
    from hale_sitl.scenario.spec import load_scenario

    option = request.config.getoption("--replay-out", default=None)

    def run(path, out_dir=None) -> ReplaySummary:
        sc = load_scenario(path)
        out = Path(out_dir or option or tmp_path_factory.mktemp("replay"))
        return ReplaySummary(replay_scenario(sc, out))

    return run
