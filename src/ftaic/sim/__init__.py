"""The closed loop: plant, sensors and controller stepped together; result objects."""
