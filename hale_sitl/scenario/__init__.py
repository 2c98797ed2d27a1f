"""Disturbance scenarios: the scenario file (TOML), its parser, the replay and its report.

* :mod:`.spec` -- the file's keys (docs/scenarios.md), parsed and validated
  into frozen dataclasses; a bad file raises :class:`ScenarioError` with one
  line naming the file, the key and why, before anything runs.
* :mod:`.build` -- the wind field, actuator / sensor / link faults of a scenario.
* :mod:`.replay` -- one scenario in lockstep (plant in-process, the autopilot
  a subprocess), many in parallel; metrics, criteria, summary.json, JUnit.
* :mod:`.plots` -- the PNG figures of a replay.
"""

from .spec import Scenario, ScenarioError, load_scenario

__all__ = ["Scenario", "ScenarioError", "load_scenario"]
