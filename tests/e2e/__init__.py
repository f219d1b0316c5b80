"""End-to-end tests: the web pages in a real browser against a real server."""
