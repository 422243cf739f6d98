"""`occluscope serve`: the browser inspector (viser).

The user watches the closed loop, sees what the car could and could not see and why each
trajectory was accepted or rejected, and tunes the thresholds live. One room per concern:

- serving: bind checks, the server start, the `Inspector` and `cmd_serve`;
- catalog: which scenarios a page may load;
- runs: the run cache and the worker thread that produces runs (no viser);
- snapshot: the frozen `View` of what a page shows at one moment;
- page: one viewer's setting, the runs it shows, its redraws and playback;
- panel: the GUI handles and their callbacks;
- text: pure formatters of a view; plot: pure chart data; scene: drawing and camera.
"""

from .serving import Inspector, cmd_serve

__all__ = ["Inspector", "cmd_serve"]
