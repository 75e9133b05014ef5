"""fem domain: linear elastic shell analysis of triangle meshes (flat facet shells).

Kernels (plain numpy/scipy, vectorized over faces):

* :mod:`.element`   CST membrane + DKT bending (Batoz 1980) + drilling, 18×18 per face
* :mod:`.assemble`  mesh checks, block-sparse assembly
* :mod:`.supports`  vertex selectors, support specs, rigid-body (insufficient supports) check
* :mod:`.loads`     load items and cases -> nodal vectors
* :mod:`.solve`     supported solve (SuperLU, one factorization for all cases), reactions
* :mod:`.stress`    membrane forces, moments, layer stresses, principal field, vertex averages
* :mod:`.shell`     ``analyze(mesh, supports, loads, ...) -> (ShellResult, warnings)``
* :mod:`.benchmarks` literature benchmark models and the openseespy peer solve
* :mod:`.types`     ``Supports`` (ShellSupports), ``Loads`` (ShellLoads), ``ShellResult``

Nodes (:mod:`.nodes`): ``fem.supports``, ``fem.loads``, ``fem.shell``. See ``README.md``.
File codecs and pictures: :mod:`.codecs` (registered when the package is imported).
"""

from . import codecs as codecs
