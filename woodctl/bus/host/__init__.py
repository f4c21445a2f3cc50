"""The host under the executor: real-time set-up, freeze probes, signals."""
