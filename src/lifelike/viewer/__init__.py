"""The browser viewer of an output folder and its self-contained report page.

* :func:`view` / :class:`ViewerServer`: ``lifelike view OUTDIR`` serves a three.js page on
  127.0.0.1 (three from the pinned npm package, no CDN) with orbit controls, one slider per
  blendshape, the thesis-7 presets, hair / wireframe / coarse toggles and a movable light.
* :func:`write_report`: ``report.html``, the photo, each stage's picture, the thesis-style tables
  and the expression contact sheet in one page that opens offline.
"""

from lifelike.viewer.report import write_report
from lifelike.viewer.server import ViewerServer, check, find_three, view

__all__ = ["ViewerServer", "view", "check", "find_three", "write_report"]
