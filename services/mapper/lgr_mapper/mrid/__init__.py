"""MRID, the mobile robot image database: a per-site object memory fed by every robot's
viewpoints, and the query-based occupancy map (QOM) of a query (mapper README, "MRID").

    from lgr_mapper.mrid import Mrid, MridConfig, SiteMemory
"""

from lgr_mapper.mrid.database import Mrid, QomConfig
from lgr_mapper.mrid.memory import MridConfig, Observation, SiteMemory, observation_of

__all__ = ["Mrid", "MridConfig", "Observation", "QomConfig", "SiteMemory", "observation_of"]
