"""The arena: pymunk physics, food and sensors (core), and the world node."""
