"""The simulation block: walker model, simulated people, floor camera, scenario world, metrics."""
