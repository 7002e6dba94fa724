"""Process plumbing every layer uses: worker processes and signals
(:mod:`~spectramesh.runtime.parallel`), outputs that appear whole or not at all
(:mod:`~spectramesh.runtime.files`) and sizes such as ``8G``
(:mod:`~spectramesh.runtime.sizes`). It imports nothing of spectramesh but the errors.
"""
