"""The guidance block: confidence, the control laws, the guidance state machine, mission geometry, localisation."""
