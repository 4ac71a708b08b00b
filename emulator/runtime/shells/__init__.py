"""The shells that move a node's datagrams: UDP (asyncio), lockstep, in memory, and
the start handshake."""
