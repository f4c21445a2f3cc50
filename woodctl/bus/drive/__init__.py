"""Drive-side set-up: bring-up, identity and limit checks, homing, the brake."""
