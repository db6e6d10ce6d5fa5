"""The shared base every layer may use: errors, atomic file writing, signal filters, parallel helpers
and the compiled-code cache.  Nothing here knows of vehicles, models or controllers."""
