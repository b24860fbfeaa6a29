"""The vehicle service: the loop, the vehicle, pacing, the parameter table, the sink contract."""
