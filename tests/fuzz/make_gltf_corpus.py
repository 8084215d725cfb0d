#!/usr/bin/env python3
# File: tests/fuzz/make_gltf_corpus.py
# Writes the glTF harness's seed corpus (corpus/gltf/): small valid and near-valid .gltf
# and .glb files made here (a buffer as a data: uri, in a .glb's binary chunk and as an
# external file; a texture; a node hierarchy with matrices, TRS and instancing; what the
# loader ignores with a note; a scene past the harness's patch limit; a node cycle), in
# the harness's layout: the glTF, then optionally a line "#file" and the bytes served for
# any external uri. Rerun it after changing that layout. The Cornell box .glb of
# tests/data is copied beside them, as a file no one here wrote.
import base64
import json
import os
import shutil
import struct
import sys
import zlib


def png(width, height, rgb):
    """An 8-bit RGB PNG of `rgb` (bytes, rows top to bottom)."""
    def chunk(kind, body):
        return (struct.pack(">I", len(body)) + kind + body +
                struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))
    rows = b"".join(b"\0" + rgb[y * width * 3:(y + 1) * width * 3] for y in range(height))
    return (b"\x89PNG\r\n\x1a\n" +
            chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def floats(values):
    return struct.pack("<%df" % len(values), *values)


def uints(values):
    return struct.pack("<%dI" % len(values), *values)


# A unit square facing +z as two indexed triangles, with uvs: positions, uvs, indices.
SQUARE = floats([0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0])
UVS = floats([0, 0, 1, 0, 1, 1, 0, 1])
INDICES = uints([0, 1, 2, 0, 2, 3])
BIN = SQUARE + UVS + INDICES

GREY = {"name": "grey", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1]}}
LIGHT = {"name": "light", "pbrMetallicRoughness": {"baseColorFactor": [0.7, 0.7, 0.7, 1]},
         "emissiveFactor": [1, 0.9, 0.8]}


def square_model(buffer_uri, uvs=False, material=0):
    """The JSON of one square mesh over BIN; buffer_uri None for a .glb's own chunk."""
    attributes = {"POSITION": 0}
    if uvs:
        attributes["TEXCOORD_0"] = 1
    buffer = {"byteLength": len(BIN)}
    if buffer_uri is not None:
        buffer["uri"] = buffer_uri
    return {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "square", "mesh": 0}],
        "meshes": [{"name": "m", "primitives": [
            {"attributes": attributes, "indices": 2, "material": material}]}],
        "materials": [LIGHT, GREY],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 4,
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "type": "VEC2", "count": 4},
            {"bufferView": 2, "componentType": 5125, "type": "SCALAR", "count": 6}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(SQUARE)},
            {"buffer": 0, "byteOffset": len(SQUARE), "byteLength": len(UVS)},
            {"buffer": 0, "byteOffset": len(SQUARE) + len(UVS), "byteLength": len(INDICES)}],
        "buffers": [buffer],
    }


def data_uri(mime, data):
    return "data:%s;base64,%s" % (mime, base64.b64encode(data).decode())


def text(model):
    return json.dumps(model, separators=(",", ":")).encode()


def glb(model, binary):
    j = text(model)
    j += b" " * (-len(j) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = (struct.pack("<I", len(j)) + b"JSON" + j +
            struct.pack("<I", len(binary)) + b"BIN\0" + binary)
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def with_file(gltf, file_bytes):
    return gltf + b"\n#file\n" + file_bytes


def main(out):
    os.makedirs(out, exist_ok=True)
    seeds = {}
    embedded = data_uri("application/octet-stream", BIN)
    seeds["square_data_uri.gltf"] = text(square_model(embedded))
    seeds["square.glb"] = glb(square_model(None), BIN)
    seeds["square_external_bin.gltf"] = with_file(text(square_model("square.bin")), BIN)
    seeds["square_missing_bin.gltf"] = text(square_model("square.bin"))

    # A 2 x 2 texture on the grey square, lit by the light square above it facing down.
    texels = bytes([255, 255, 255, 200, 30, 30, 30, 30, 200, 188, 188, 188])
    image = png(2, 2, texels)
    m = square_model(embedded, uvs=True)
    m["nodes"] = [{"name": "floor", "mesh": 1},
                  {"name": "lamp", "mesh": 0, "translation": [0, 0, 1],
                   "rotation": [1, 0, 0, 0]}]
    m["scenes"] = [{"nodes": [0, 1]}]
    m["meshes"].append({"name": "textured", "primitives": [
        {"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 2}]})
    m["materials"].append({"name": "tex", "pbrMetallicRoughness": {
        "baseColorFactor": [0.8, 0.8, 0.8, 1], "baseColorTexture": {"index": 0}}})
    m["textures"] = [{"source": 0, "sampler": 0}]
    m["samplers"] = [{"wrapS": 33071, "wrapT": 10497}]
    m["images"] = [{"uri": data_uri("image/png", image)}]
    seeds["texture_data_uri.gltf"] = text(m)
    m["images"] = [{"uri": "tex.png"}]
    seeds["texture_external.gltf"] = with_file(text(m), image)
    # The image in the .glb's binary chunk, through a buffer view.
    g = json.loads(text(m))
    g["buffers"] = [{"byteLength": len(BIN) + len(image)}]
    g["bufferViews"].append({"buffer": 0, "byteOffset": len(BIN), "byteLength": len(image)})
    g["images"] = [{"bufferView": 3, "mimeType": "image/png"}]
    seeds["texture_buffer_view.glb"] = glb(g, BIN + image)

    # A hierarchy: a root with a matrix, children with TRS (one mirrored), the mesh under
    # two nodes, emission with KHR_materials_emissive_strength.
    m = square_model(embedded)
    m["materials"][0] = dict(LIGHT, extensions={
        "KHR_materials_emissive_strength": {"emissiveStrength": 4}})
    m["extensionsUsed"] = ["KHR_materials_emissive_strength"]
    m["nodes"] = [
        {"name": "root", "children": [1, 2],
         "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 2, 1]},
        {"name": "left", "children": [3], "translation": [-1, 0, 0],
         "scale": [2, 2, 2]},
        {"name": "right", "mesh": 0, "translation": [1, 0, 0], "scale": [-1, 1, 1]},
        {"name": "leaf", "mesh": 1, "rotation": [0, 0.7071068, 0, 0.7071068]}]
    m["meshes"].append({"name": "grey", "primitives": [
        {"attributes": {"POSITION": 0}, "indices": 2, "material": 1}]})
    seeds["hierarchy.gltf"] = text(m)
    # No scene: every node that is no other's child is a root.
    del m["scene"], m["scenes"]
    seeds["hierarchy_no_scene.gltf"] = text(m)

    # What the loader ignores with a note: other modes, a camera, an unknown extension,
    # a double-sided blended material, an animation-free skinless node.
    m = square_model(embedded)
    m["meshes"][0]["primitives"].append(
        {"attributes": {"POSITION": 0}, "material": 1, "mode": 1})
    m["meshes"][0]["primitives"].append(
        {"attributes": {"POSITION": 0}, "indices": 2, "material": 1, "mode": 5})
    m["cameras"] = [{"type": "perspective", "perspective": {"yfov": 0.8, "znear": 0.1}}]
    m["extensionsUsed"] = ["EXT_unknown"]
    m["materials"][1] = dict(GREY, doubleSided=True, alphaMode="BLEND")
    seeds["ignored_parts.gltf"] = text(m)

    # Near-valid: past the harness's 256 patches by instancing (2 triangles x 130
    # nodes); a node cycle; an index past the vertices; a required unknown extension.
    m = square_model(embedded)
    m["nodes"] = [{"mesh": 0, "translation": [i, 0, 0]} for i in range(130)]
    m["scenes"] = [{"nodes": list(range(130))}]
    seeds["too_many_patches.gltf"] = text(m)
    m = square_model(embedded)
    m["nodes"] = [{"mesh": 0, "children": [1]}, {"children": [0]}]
    seeds["node_cycle.gltf"] = text(m)
    bad = SQUARE + UVS + uints([0, 1, 2, 0, 2, 9])
    m = square_model(data_uri("application/octet-stream", bad))
    seeds["index_out_of_range.gltf"] = text(m)
    m = square_model(embedded)
    m["extensionsRequired"] = m["extensionsUsed"] = ["KHR_draco_mesh_compression"]
    seeds["required_extension.gltf"] = text(m)

    for name, data in seeds.items():
        with open(os.path.join(out, name), "wb") as f:
            f.write(data)
    here = os.path.dirname(os.path.abspath(__file__))
    shutil.copy(os.path.join(here, "..", "data", "CornellBox-Original.glb"),
                os.path.join(out, "cornell_original.glb"))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else
         os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus", "gltf"))
