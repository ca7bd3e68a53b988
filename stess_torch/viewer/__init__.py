"""Browser views of a robot, its scene and its roll-outs, drawn with viser (the ``viewer`` extra).

The only package of stess_torch that imports viser: everything else stays
importable without it (``tests/test_viewer.py`` checks). Three views share one
drawing of the world (:class:`WorldView`):

- :class:`RunView`, a finished run directory (``stess-view RUN_DIR``): roll-out
  traces coloured by return, a roll-out slider, play/pause over time, the
  binding clearance pair and each level's slack at the current step;
- :class:`LiveView`, a training run (``train.py view=true``): a ``TrialRunner``
  observer that shows the newest roll-out of each trial;
- :func:`serve_demo`, the demo hierarchy with draggable target and obstacle.

viser's web server sends its own bundled client page and nothing from disk
besides it; the run's data reach the browser only as scene messages over its
websocket, so no file of the run directory (or elsewhere) is served.
"""

from .demo import DemoLoop, serve_demo, wait_forever
from .live import LiveView
from .measures import binding_pair, clearance_along, kernel_points
from .run_view import RunView, Tab, level_slacks
from .world import WorldView, start_server

__all__ = [
    "DemoLoop",
    "LiveView",
    "RunView",
    "WorldView",
    "Tab",
    "binding_pair",
    "clearance_along",
    "kernel_points",
    "level_slacks",
    "serve_demo",
    "start_server",
    "wait_forever",
]
