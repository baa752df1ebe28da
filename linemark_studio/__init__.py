"""LineMark Studio: the viser web app over the LineMark library (inspect, annotate, compare, profile).

Start it with ``linemark-studio [SEQ ...]`` (see :func:`linemark_studio.app.main`) or in Python::

    from linemark_studio.app import StudioApp
    from linemark_studio.source import SequenceSource
    app = StudioApp(SequenceSource.open(path), annotations_root="labels", port=0)
    print(app.url)
"""
