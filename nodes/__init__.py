"""The node library: shared geometric types (:mod:`.types`, codecs in :mod:`.codecs`), the
geometry core (:mod:`.geometry`) and one package per domain."""

from . import codecs as codecs
