"""HTTP routers: maps, behavioural maps, robots, health."""
