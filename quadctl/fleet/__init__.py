"""What a vehicle of a fleet knows of the others (SPEC §7): their states and plans."""
