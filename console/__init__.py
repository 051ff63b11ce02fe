"""The operator's console: the live rig in a browser (``vfish console``, the ``console`` node).

A pure core (:mod:`console.token`, :mod:`console.draw`, :mod:`console.state`, :mod:`console.commands`),
the web server (:mod:`console.server`, aiohttp) and the node that feeds it from the wire
(:mod:`console.node`); the page itself is static files in ``console/static``.
"""
