"""frame domain: FrameForm welded steel-bar frames (FrameForm I pipeline and FrameForm II
analysis, fabrication rules, optimization). Types: :mod:`.types`; file codecs and pictures:
:mod:`.codecs` (registered when the package is imported); nodes: :mod:`.nodes`; every other
module is a kernel."""

from . import codecs as codecs
