"""The executor's cyclic loop: phases, stops, watchdogs, monitoring, feedback."""
