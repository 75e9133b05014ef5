"""sculpt domain: RobotSculptor clay sculpting with a wire-loop tool on a UR5 and a turntable
(style: patches, toolpaths, tool frames; robot: planning, simulation, URScript). Types:
:mod:`.types`; file codecs and pictures: :mod:`.codecs` (registered when the package is
imported); nodes: :mod:`.nodes`; every other module is a kernel."""

from . import codecs as codecs
