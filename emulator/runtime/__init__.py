"""Runtime: the UDP shell, the in-memory network, the start handshake, options, processes."""
