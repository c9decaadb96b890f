"""The experiment, in five rooms: cli (the commands), log (the MCAP format), trial (one trial),
session (a study), tools (replay, inspection)."""
