"""The live map of a flight in the browser (`gcs fly --web`) and the replay of a run
folder on the same page (`gcs view RUN`): docs/web-map.md.

scene.py builds the page's data (pure functions of the mission, the plans and the
vehicles' state), live.py reads it off a running flight, replay.py off a run folder,
server.py serves the page and its data (aiohttp, in the flight's own event loop)."""
