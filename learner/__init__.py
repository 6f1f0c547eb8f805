"""The learner: consumes trajectory chunks, runs an algorithm's updates, broadcasts versioned weights."""
