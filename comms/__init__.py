"""Message protocol, zenoh session setup, random streams and the proximity broker."""
