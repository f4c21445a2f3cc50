"""CiA 301/402 knowledge shared by the executor and the simulated drives."""
