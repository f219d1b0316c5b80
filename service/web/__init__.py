"""Server-rendered HTML pages of the service (no front-end build): ``GET /`` and the camera pages."""
