"""Offline analysis of flight logs: PX4's ULog, the companion's flight.ulg / history.csv and tlogs (``slungload analyze``)."""
