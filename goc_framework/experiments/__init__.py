"""Running, sweeping, recording, benchmarking and reporting episodes."""
