"""simwire workbench: a local browser workbench (simwire workbench FOLDER).

Modules (importing this package imports none of them, so ``import simwire`` needs no
aiohttp): :mod:`.server` the aiohttp application (``make_app``, ``serve``),
:mod:`.runs` runs in a worker thread with a queue and their server-sent events,
:mod:`.files` paths kept inside FOLDER and saving values back into the YAML,
:mod:`.analysis` linearize / root locus / design / FMU export / report answers,
``static/`` the page.  Needs ``pip install 'simwire[workbench]'`` (aiohttp, ruamel.yaml).
"""
