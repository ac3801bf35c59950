"""The MuJoCo needle-threading simulator, the scripted teleoperator and synthetic gaze."""
