"""The live view records every tick of the in-process closed loop (``graspstate control --view``) to a .rrd."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.control.experiments import ExperimentConfig, run_assessor, run_closed_loop
from graspstate.control.policies import create_controller
from graspstate.sim.objects import load_catalogue
from graspstate.sim.trial import TrialConfig
from tests.rig.conftest import OBJECT, SHORT, constant_run

pytest.importorskip("rerun")


def test_control_streams_to_an_rrd(tmp_path):
    from graspstate.rig.view import LiveView, taxel_map

    assert taxel_map(np.zeros((4, 4, 3), np.uint8), scale=8).shape == (32, 32, 3)
    path = tmp_path / "control.rrd"
    with LiveView(path) as view:
        run_closed_loop(load_catalogue().get(OBJECT), run_assessor(constant_run(0)), create_controller("paper"),
                        "sliding", ExperimentConfig(), TrialConfig(**SHORT), view=view)
        assert view.ticks == 35
    assert path.stat().st_size > 2000


def test_the_twin_streams_its_ticks_to_an_rrd(tmp_path):
    import time

    from graspstate.rig.twin import Twin
    from graspstate.rig.view import LiveView
    from tests.rig.conftest import twin_config

    path = tmp_path / "twin.rrd"
    with LiveView(path) as view:
        with Twin(twin_config(), view=view):
            time.sleep(0.4)
        assert view.ticks >= 5  # about 12 camera ticks at 30 Hz, each with frame, taxels and true state
    assert path.stat().st_size > 2000
