#!/usr/bin/env python3
"""Generates orthonav's MAVLink tables from the official XML message definitions.

Run by CMake at build time (and by scripts/fuzz.sh). Standard library only. Outputs:
  <out>/mavlink/generated_table.cpp  every message of the dialect: id, name, CRC_EXTRA, min/max payload
                                     length and the fields in wire order (for generic decoding and dump)
  <out>/mavlink/messages.hpp         typed structs with pack/unpack for the messages orthonav uses,
                                     plus the enum values it needs, all taken from the XML

CRC_EXTRA follows the MAVLink serialization spec: CRC-16/MCRF4XX over "NAME " then, for every
non-extension field in wire order, "type " "name " and (for arrays) the length byte; folded to 8 bits.
"""
import argparse
import os
import re
import sys
import xml.etree.ElementTree as ET

TYPE_SIZE = {
    "char": 1, "int8_t": 1, "uint8_t": 1, "uint8_t_mavlink_version": 1,
    "int16_t": 2, "uint16_t": 2,
    "int32_t": 4, "uint32_t": 4, "float": 4,
    "int64_t": 8, "uint64_t": 8, "double": 8,
}
TYPE_ENUM = {
    "char": "kChar", "int8_t": "kInt8", "uint8_t": "kUint8", "uint8_t_mavlink_version": "kUint8",
    "int16_t": "kInt16", "uint16_t": "kUint16", "int32_t": "kInt32", "uint32_t": "kUint32",
    "float": "kFloat", "int64_t": "kInt64", "uint64_t": "kUint64", "double": "kDouble",
}
CPP_TYPE = {
    "char": "char", "int8_t": "int8_t", "uint8_t": "uint8_t", "uint8_t_mavlink_version": "uint8_t",
    "int16_t": "int16_t", "uint16_t": "uint16_t", "int32_t": "int32_t", "uint32_t": "uint32_t",
    "float": "float", "int64_t": "int64_t", "uint64_t": "uint64_t", "double": "double",
}
CPP_KEYWORDS = {"class", "struct", "union", "default", "register", "template", "new", "delete", "operator",
                "namespace", "int", "char", "float", "double", "unsigned", "signed", "auto", "this"}


class Field:
    def __init__(self, name, type_text, extension, units):
        m = re.fullmatch(r"([a-z0-9_]+)(?:\[(\d+)\])?", type_text)
        if not m or m.group(1) not in TYPE_SIZE:
            raise ValueError(f"unsupported field type '{type_text}' for field '{name}'")
        self.name = name
        self.base = m.group(1)
        self.array_len = int(m.group(2)) if m.group(2) else 0
        self.extension = extension
        self.units = units or ""
        self.offset = 0

    @property
    def elem_size(self):
        return TYPE_SIZE[self.base]

    @property
    def size(self):
        return self.elem_size * max(1, self.array_len)


class Message:
    def __init__(self, msg_id, name, fields):
        self.id = msg_id
        self.name = name
        self.fields_xml = fields  # XML order
        base = [f for f in fields if not f.extension]
        ext = [f for f in fields if f.extension]
        # Wire order: base fields sorted by element size, largest first (stable); extensions after, in XML order.
        self.wire = sorted(base, key=lambda f: -f.elem_size) + ext
        off = 0
        for f in self.wire:
            f.offset = off
            off += f.size
        self.max_len = off
        self.min_len = sum(f.size for f in base)
        self.crc_extra = crc_extra(name, sorted(base, key=lambda f: -f.elem_size))


def crc_accumulate(byte, crc):
    tmp = byte ^ (crc & 0xFF)
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


def crc_string(text, crc):
    for b in text.encode("ascii"):
        crc = crc_accumulate(b, crc)
    return crc


def crc_extra(name, base_wire_fields):
    crc = crc_string(name + " ", 0xFFFF)
    for f in base_wire_fields:
        base = "uint8_t" if f.base == "uint8_t_mavlink_version" else f.base
        crc = crc_string(base + " ", crc)
        crc = crc_string(f.name + " ", crc)
        if f.array_len:
            crc = crc_accumulate(f.array_len, crc)
    return (crc & 0xFF) ^ (crc >> 8)


def load_dialect(xml_dir, top):
    """Messages and enums from `top` and everything it includes (missing includes are reported, skipped)."""
    messages, enums, seen = {}, {}, set()

    def load(fname):
        if fname in seen:
            return
        seen.add(fname)
        path = os.path.join(xml_dir, fname)
        if not os.path.exists(path):
            print(f"gen_mavlink: note: include {fname} not present in {xml_dir}, skipped", file=sys.stderr)
            return
        root = ET.parse(path).getroot()
        for inc in root.findall("include"):
            load(inc.text.strip())
        for en in root.iter("enum"):
            name = en.get("name")
            entries = enums.setdefault(name, [])
            last = entries[-1][1] if entries else -1
            for e in en.findall("entry"):
                v = e.get("value")
                value = int(v, 0) if v is not None else last + 1
                entries.append((e.get("name"), value))
                last = value
        for m in root.iter("message"):
            fields, ext = [], False
            for child in m:
                if child.tag == "extensions":
                    ext = True
                elif child.tag == "field":
                    fields.append(Field(child.get("name"), child.get("type"), ext, child.get("units")))
            msg = Message(int(m.get("id")), m.get("name"), fields)
            if msg.id in messages and messages[msg.id].name != msg.name:
                raise ValueError(f"message id {msg.id} defined twice ({messages[msg.id].name}, {msg.name})")
            messages[msg.id] = msg

    load(top)
    return messages, enums


def camel(name):
    return "".join(p.capitalize() for p in name.lower().split("_"))


def member(name):
    return name + "_" if name in CPP_KEYWORDS else name


def write_table(messages, path):
    out = []
    out.append("// GENERATED by src/mavlink/gen_mavlink.py from the MAVLink XML definitions. Do not edit.\n")
    out.append('#include "mavlink/message_table.hpp"\n\n#include <algorithm>\n#include <array>\n#include <string_view>\n\n')
    out.append("namespace orthonav::mavlink {\nnamespace {\n\n")
    ordered = sorted(messages.values(), key=lambda m: m.id)
    for m in ordered:
        out.append(f"constexpr FieldInfo kFields{m.id}[] = {{\n")
        for f in m.fields_xml:
            out.append(f'    {{"{f.name}", FieldType::{TYPE_ENUM[f.base]}, {f.array_len}, {f.offset}, '
                       f'{"true" if f.extension else "false"}, "{f.units}"}},\n')
        if not m.fields_xml:
            out.append('    {"", FieldType::kUint8, 0, 0, false, ""},\n')
        out.append("};\n")
    out.append(f"\nconstexpr std::array<MessageInfo, {len(ordered)}> kMessages{{{{\n")
    for m in ordered:
        n = len(m.fields_xml)
        out.append(f'    {{{m.id}u, "{m.name}", {m.crc_extra}, {m.min_len}, {m.max_len}, '
                   f'std::span<const FieldInfo>(kFields{m.id}, {n})}},\n')
    out.append("}};\n\n}  // namespace\n\n")
    out.append("std::span<const MessageInfo> all_messages() { return kMessages; }\n\n")
    out.append("const MessageInfo* find_message(uint32_t id) {\n"
               "  const auto it = std::lower_bound(kMessages.begin(), kMessages.end(), id,\n"
               "                                   [](const MessageInfo& m, uint32_t v) { return m.id < v; });\n"
               "  return it != kMessages.end() && it->id == id ? &*it : nullptr;\n}\n\n")
    out.append("const MessageInfo* find_message(std::string_view name) {\n"
               "  for (const auto& m : kMessages)\n    if (name == m.name) return &m;\n  return nullptr;\n}\n\n")
    out.append("}  // namespace orthonav::mavlink\n")
    write_if_changed(path, "".join(out))


def write_typed(messages, enums, typed_names, enum_names, path):
    by_name = {m.name: m for m in messages.values()}
    out = []
    out.append("// GENERATED by src/mavlink/gen_mavlink.py from the MAVLink XML definitions. Do not edit.\n")
    out.append("// Typed MAVLink messages orthonav uses: fields named and typed as in the XML, pack() writes the\n")
    out.append("// full (max-length) little-endian payload, unpack() reads a zero-extended one.\n")
    out.append("#pragma once\n\n#include <array>\n#include <cstdint>\n#include <span>\n\n#include \"mavlink/wire.hpp\"\n\n")
    out.append("namespace orthonav::mavlink {\n\n")
    out.append("namespace enums {\n")
    for en in enum_names:
        if en not in enums:
            raise ValueError(f"enum {en} not found in the XML")
        out.append(f"// {en}\n")
        for name, value in enums[en]:
            out.append(f"inline constexpr uint32_t {name} = {value}u;\n")
    out.append("}  // namespace enums\n\n")
    for name in typed_names:
        if name not in by_name:
            raise ValueError(f"message {name} not found in the XML")
        m = by_name[name]
        cls = camel(name)
        out.append(f"struct {cls} {{\n")
        out.append(f"  static constexpr uint32_t kId = {m.id};\n")
        out.append(f'  static constexpr const char* kName = "{m.name}";\n')
        out.append(f"  static constexpr uint8_t kCrcExtra = {m.crc_extra};\n")
        out.append(f"  static constexpr uint8_t kMinLen = {m.min_len};\n")
        out.append(f"  static constexpr uint8_t kMaxLen = {m.max_len};\n\n")
        for f in m.fields_xml:
            t = CPP_TYPE[f.base]
            unit = f"  // {f.units}" if f.units else ""
            ext = "  // extension" if f.extension else ""
            if f.array_len:
                out.append(f"  std::array<{t}, {f.array_len}> {member(f.name)}{{}};{unit}{ext}\n")
            else:
                out.append(f"  {t} {member(f.name)} = 0;{unit}{ext}\n")
        out.append("\n  void pack(std::span<uint8_t, kMaxLen> p) const {\n")
        for f in m.wire:
            if f.array_len:
                out.append(f"    wire::put_array(p.data() + {f.offset}, {member(f.name)});\n")
            else:
                out.append(f"    wire::put(p.data() + {f.offset}, {member(f.name)});\n")
        out.append("  }\n")
        out.append(f"  static {cls} unpack(std::span<const uint8_t, kMaxLen> p) {{\n    {cls} m;\n")
        for f in m.wire:
            if f.array_len:
                out.append(f"    wire::get_array(p.data() + {f.offset}, m.{member(f.name)});\n")
            else:
                out.append(f"    wire::get(p.data() + {f.offset}, m.{member(f.name)});\n")
        out.append("    return m;\n  }\n")
        out.append("};\n\n")
    out.append("}  // namespace orthonav::mavlink\n")
    write_if_changed(path, "".join(out))


def write_if_changed(path, text):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            if f.read() == text:
                return
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--xml-dir", required=True)
    ap.add_argument("--dialect", default="ardupilotmega.xml")
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--typed", required=True, help="comma-separated message names for typed structs")
    ap.add_argument("--enums", required=True, help="comma-separated enum names to export")
    a = ap.parse_args()
    messages, enums = load_dialect(a.xml_dir, a.dialect)
    if not messages:
        sys.exit(f"gen_mavlink: no messages found under {a.xml_dir}/{a.dialect}")
    write_table(messages, os.path.join(a.out_dir, "mavlink", "generated_table.cpp"))
    write_typed(messages, enums, [n for n in a.typed.split(",") if n], [n for n in a.enums.split(",") if n],
                os.path.join(a.out_dir, "mavlink", "messages.hpp"))


if __name__ == "__main__":
    main()
