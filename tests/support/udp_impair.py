"""The seeded UDP impairment proxy of the tests: ``sim_bridge.hitl.impairment`` (also used by
``tools/outcome_campaign.py``)."""
from sim_bridge.hitl.impairment import ImpairmentProxy  # noqa: F401
