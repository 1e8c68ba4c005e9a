"""The API's routes, one module (one ``router``) per resource; :func:`service.api.app.create_app`
includes them in this order: parts, plans, viewpoints, robots, events, operations."""
