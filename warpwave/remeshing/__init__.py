"""Building blocks of :func:`warpwave.remesh` (remeshing an open face mesh to subdivision connectivity).

The public entry point is :mod:`warpwave.remesher`; these modules are internal:

- :mod:`.checks`   input validation (open, manifold, connected, disk with holes, no zero-area face)
- :mod:`.flatten`  virtual hole fills and the global parameterisation (mean-value Tutte + SLIM)
- :mod:`.locate`   vectorised point location in a 2D triangulation
- :mod:`.arcs`     positions along boundary loops by 3D arc length
- :mod:`.base`     the 2D base triangulation (Shewchuk's Triangle), sized by 3D area
- :mod:`.fine`     semi-regular points in the parameter domain and the sparse maps to and from the surface
- :mod:`.quality`  the quality report
- :mod:`.motion`   boundary-loop sampling factors from example frames (``remesh(examples=...)``)
"""
