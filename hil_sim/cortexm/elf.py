"""Just enough of an ELF32 little-endian reader for the emulator: the loadable segments and
the symbol table of one linked firmware image (arm-none-eabi-gcc output)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

PT_LOAD = 1
SHT_SYMTAB = 2


@dataclass(frozen=True)
class Segment:
    """One PT_LOAD segment: ``data`` (file bytes) at ``address``, zero-filled to ``size``."""

    address: int
    data: bytes
    size: int


@dataclass(frozen=True)
class Symbol:
    """A symbol's address (the Thumb bit cleared for functions) and size [bytes]."""

    address: int
    size: int
    is_function: bool


@dataclass(frozen=True)
class Image:
    """A linked image: its segments and its symbols by name."""

    segments: tuple[Segment, ...]
    symbols: dict[str, Symbol]


def read(path: Path) -> Image:
    """The segments and symbols of the ELF32 file ``path``; ValueError if it is not one."""
    blob = path.read_bytes()
    if blob[:4] != b"\x7fELF" or blob[4] != 1 or blob[5] != 1:
        raise ValueError(f"{path}: not a little-endian ELF32 file")
    (phoff, shoff, _flags, _ehsize, phentsize, phnum, shentsize, shnum,
     _shstrndx) = struct.unpack_from("<IIIHHHHHH", blob, 28)
    segments = []
    for k in range(phnum):
        p_type, offset, vaddr, _paddr, filesz, memsz = struct.unpack_from(
            "<IIIIII", blob, phoff + k * phentsize)
        if p_type == PT_LOAD and memsz:
            segments.append(Segment(vaddr, blob[offset:offset + filesz], memsz))
    sections = [struct.unpack_from("<IIIIIIIIII", blob, shoff + k * shentsize)
                for k in range(shnum)]
    symbols: dict[str, Symbol] = {}
    for _name, sh_type, _fl, _addr, offset, size, link, _info, _align, entsize in sections:
        if sh_type != SHT_SYMTAB:
            continue
        strtab = sections[link]
        names = blob[strtab[4]:strtab[4] + strtab[5]]
        for at in range(offset, offset + size, entsize):
            st_name, value, st_size, info, _other, _shndx = struct.unpack_from(
                "<IIIBBH", blob, at)
            name = names[st_name:names.index(b"\0", st_name)].decode()
            kind = info & 0xF
            if name and kind in (1, 2):  # STT_OBJECT, STT_FUNC
                symbols[name] = Symbol(value & ~1, st_size, kind == 2)
    return Image(tuple(segments), symbols)
