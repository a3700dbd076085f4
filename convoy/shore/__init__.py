"""The shore station: listens to a fleet whenever a link exists; no agent depends on it."""
