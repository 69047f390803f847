"""The HTTP side: the aiohttp server, auth, request bodies, errors, OpenAPI, origin checks, client events, uploads."""
