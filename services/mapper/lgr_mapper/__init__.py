"""LGR mapper service: occupancy grid, frontier list and its rules, fused reciprocal-rank score
map, object memory.

The core's API (what the service, the benchmarks and the tests call):

    from lgr_mapper import MapperConfig, MapperCore, process_viewpoint
"""

__version__ = "0.1.0"

from lgr_mapper.config import MapperConfig  # noqa: E402
from lgr_mapper.core import MapperCore, process_viewpoint  # noqa: E402

__all__ = ["MapperConfig", "MapperCore", "process_viewpoint", "__version__"]
