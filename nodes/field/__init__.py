

from . import codecs as codecs
