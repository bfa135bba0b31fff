"""Tests on a real SocketCAN vcan bus; see conftest.py for fixtures and modes."""
