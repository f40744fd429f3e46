import sys
from pathlib import Path

import pytest

SIM = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(SIM))
sys.path.insert(0, str(Path(__file__).resolve().parent))

ROBOT = SIM / "robots" / "panda-diffdrive.toml"
WORLDS = SIM / "worlds"


@pytest.fixture
def robot_path():
    return ROBOT


@pytest.fixture
def world_path():
    return lambda name: WORLDS / f"{name}.toml"


@pytest.fixture
def make_sim():
    from wbmpc_sim.config import load_robot, load_world
    from wbmpc_sim.physics import Sim

    made = []

    def make(world="door", world_file=None):
        s = Sim(load_robot(ROBOT), load_world(world_file or WORLDS / f"{world}.toml"))
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()
