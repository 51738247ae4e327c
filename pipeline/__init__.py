"""Survey-wide orchestration: the dask graph, georeferencing, association,
fusion, reports, configuration and the ``mlo`` command line."""

from mlo import __version__

__all__ = ["__version__"]
