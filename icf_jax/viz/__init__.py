"""Browser visualisation with viser: the live viewer, replays of recorded runs, agent batches."""

from .app import Viewer as Viewer
from .replay import RunReplay as RunReplay
from .replay import embed as embed
from .replay import load_run as load_run
from .replay import show_agents as show_agents
from .scene import SceneLayers as SceneLayers
