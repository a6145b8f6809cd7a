"""The ``peac`` command: parses, calls the library, prints."""
