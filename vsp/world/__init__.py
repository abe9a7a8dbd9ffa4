"""The simulated world (robot + synthetic camera) as a robot cell runs it: its own loop, in its own process."""
