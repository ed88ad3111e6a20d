"""Pydantic models of the HTTP API (requests with Field constraints, responses).

Request models forbid unknown fields: a typo in a safety limit must answer 422, not be
silently ignored.
"""
