"""wheelchair-view: the chair's screen, a web page served by an unprivileged process beside the daemon.

It talks to the daemon only through the control socket (`map`, `subscribe`,
and the ordinary requests); the safety daemon serves no HTTP. Modules:
`settings` (where it listens, pydantic), `access` (the token that moving
requests need), `link` (the asyncio client of the control socket, reconnecting),
`app` (the aiohttp routes), `cli` (the command). The page itself is in
`static/` and ships with the package: no build step, nothing from the internet.
"""
