"""Truth: the scenario and its loader, geodesy, the formation's flight, tracks."""
