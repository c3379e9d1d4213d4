"""The seeded UDP impairment proxy of the tests: ``sim_bridge.impairment`` (also used by
``tools/outcome_campaign.py``)."""
from sim_bridge.impairment import ImpairmentProxy  # noqa: F401
