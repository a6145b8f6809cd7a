"""Run a TensorFlow Object Detection API SSD graph in OpenCV DNN, without TensorFlow.

OpenCV's TensorFlow importer reads the convolutional body of a frozen detection graph but
not the API's pre- and post-processing (a while-loop over the batch, box decoding,
per-class NMS). Given a text graph that describes the body and ends in OpenCV's own
PriorBox and DetectionOutput layers, ``cv2.dnn.readNetFromTensorflow(pb, pbtxt)`` takes
the weights from the frozen graph and the structure from the text. ``text_graph`` writes
that text from the frozen graph and the model's pipeline configuration:

1. ``cv2.dnn.writeTextGraph`` dumps the frozen graph's nodes as protobuf text (no weights);
2. the body is every node the box predictors depend on, walked back from their outputs
   to the end of the preprocessing; Identity nodes are skipped and constants are left to
   the frozen graph. The preprocessing itself (resize to the fixed shape, x / 127.5 - 1)
   is done on the input blob instead (``SSDConfig.blob``);
3. the head: each layer's class and box outputs flattened and concatenated, the anchors
   of the configuration's SSD anchor generator as PriorBox layers with explicit sizes,
   sigmoid scores, and DetectionOutput with the box coder's variances and the NMS of
   the configuration.

Everything is derived from the two files in a fixed order, so equal inputs give equal text.
"""

from __future__ import annotations

import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Union

import cv2
import numpy as np

from peac.errors import PeacError

#: protobuf text: a list of (field, value); a value is a raw scalar token or a nested list
Fields = list[tuple[str, Union[str, "Fields"]]]

#: the ops the convolutional body of an SSD MobileNet graph is made of
BODY_OPS = frozenset({"Conv2D", "DepthwiseConv2dNative", "FusedBatchNorm", "FusedBatchNormV3", "BiasAdd", "Add", "AddV2", "Relu6", "Relu"})
#: the attributes OpenCV reads from those ops (dtype tags and training flags are dropped)
BODY_ATTRS = ("data_format", "dilations", "epsilon", "padding", "strides")
#: where the Object Detection API's preprocessing ends and the feature extractor begins
PREPROCESSED = "Preprocessor/sub"

_TOKENS = re.compile(r"""\s+|\#[^\n]*|"(?:[^"\\\n]|\\.)*"|'(?:[^'\\\n]|\\.)*'|[{}\[\]<>:,;]|[^\s{}\[\]<>:,;"'\#]+|(.)""")
_OPEN = {"{": "}", "<": ">"}


# --- protobuf text format -----------------------------------------------------------------
def parse_text_proto(text: str, where=None) -> Fields:
    """Fields of a protobuf text message (pipeline configs, graph dumps); scalars stay raw tokens."""
    tokens = []
    for m in _TOKENS.finditer(text):
        if m.group(1) is not None:
            raise PeacError(f"not protobuf text: unexpected {m.group(1)!r} at offset {m.start()}", path=where)
        tok = m.group(0)
        if not tok[0].isspace() and tok[0] != "#":
            tokens.append(tok)
    pos = 0
    stack: list[tuple[Fields, str | None]] = [([], None)]
    while pos < len(tokens):
        fields, end = stack[-1]
        tok = tokens[pos]
        pos += 1
        if tok == end:
            stack.pop()
            continue
        if tok in "{}[]<>:,;":
            if tok in ",;":
                continue
            raise PeacError(f"not protobuf text: {tok!r} where a field name belongs (token {pos})", path=where)
        if pos < len(tokens) and tokens[pos] == ":":
            pos += 1
        if pos >= len(tokens):
            raise PeacError(f"not protobuf text: field {tok} has no value", path=where)
        value = tokens[pos]
        pos += 1
        if value in _OPEN:
            inner: Fields = []
            fields.append((tok, inner))
            stack.append((inner, _OPEN[value]))
        elif value == "[":
            while pos < len(tokens) and tokens[pos] != "]":
                if tokens[pos] != ",":
                    fields.append((tok, tokens[pos]))
                pos += 1
            pos += 1
        elif value in "{}[]<>:,;":
            raise PeacError(f"not protobuf text: field {tok} has value {value!r}", path=where)
        else:
            fields.append((tok, value))
    if len(stack) != 1:
        raise PeacError(f"not protobuf text: a message is not closed ('{stack[-1][1]}' missing)", path=where)
    return stack[0][0]


def format_text_proto(fields: Fields, indent: int = 0) -> list[str]:
    """Lines of protobuf text for ``fields`` (the inverse of ``parse_text_proto``)."""
    pad, lines = " " * indent, []
    for name, value in fields:
        if isinstance(value, list):
            lines.append(f"{pad}{name} {{")
            lines.extend(format_text_proto(value, indent + 2))
            lines.append(f"{pad}}}")
        else:
            lines.append(f"{pad}{name}: {value}")
    return lines


def unquote(token: str) -> str:
    if len(token) >= 2 and token[0] == token[-1] and token[0] in "\"'":
        return re.sub(r"\\(.)", r"\1", token[1:-1])
    return token


def values(fields: Fields, name: str) -> list:
    return [v for k, v in fields if k == name]


def one(fields: Fields, name: str, where=None, default=None):
    found = values(fields, name)
    if not found:
        if default is not None:
            return default
        raise PeacError(f"pipeline configuration has no {name}", path=where)
    return found[0]


# --- the pipeline configuration -----------------------------------------------------------
@dataclass(frozen=True)
class SSDConfig:
    """The inference part of an SSD pipeline configuration (``model { ssd { ... } }``)."""

    num_classes: int
    height: int
    width: int
    num_layers: int
    min_scale: float
    max_scale: float
    aspect_ratios: tuple[float, ...]
    reduce_boxes_in_lowest_layer: bool
    interpolated_scale_aspect_ratio: float
    box_scales: tuple[float, float, float, float]  # y, x, height, width
    score_threshold: float
    iou_threshold: float
    max_detections_per_class: int
    max_total_detections: int

    @classmethod
    def read(cls, path: str | Path) -> "SSDConfig":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise PeacError(f"cannot read the pipeline configuration ({exc})", path=path) from None
        return cls.from_fields(parse_text_proto(text, where=path), where=path)

    @classmethod
    def from_fields(cls, fields: Fields, where=None) -> "SSDConfig":
        ssd = one(one(fields, "model", where), "ssd", where)
        resizer = one(one(ssd, "image_resizer", where), "fixed_shape_resizer", where)
        anchors = one(one(ssd, "anchor_generator", where), "ssd_anchor_generator", where)
        coder = one(one(ssd, "box_coder", where), "faster_rcnn_box_coder", where)
        post = one(ssd, "post_processing", where)
        nms = one(post, "batch_non_max_suppression", where)
        if one(post, "score_converter", where) != "SIGMOID":
            raise PeacError("only SSD graphs with score_converter: SIGMOID are supported", path=where)
        if not values(one(ssd, "box_predictor", where), "convolutional_box_predictor"):
            raise PeacError("only SSD graphs with a convolutional_box_predictor are supported", path=where)
        try:
            return cls(
                num_classes=int(one(ssd, "num_classes", where)),
                height=int(one(resizer, "height", where)),
                width=int(one(resizer, "width", where)),
                num_layers=int(one(anchors, "num_layers", where, "6")),
                min_scale=float(one(anchors, "min_scale", where, "0.2")),
                max_scale=float(one(anchors, "max_scale", where, "0.95")),
                aspect_ratios=tuple(float(a) for a in values(anchors, "aspect_ratios")),
                reduce_boxes_in_lowest_layer=one(anchors, "reduce_boxes_in_lowest_layer", where, "true") == "true",
                interpolated_scale_aspect_ratio=float(one(anchors, "interpolated_scale_aspect_ratio", where, "1.0")),
                box_scales=tuple(float(one(coder, k, where, d)) for k, d in
                                 (("y_scale", "10.0"), ("x_scale", "10.0"), ("height_scale", "5.0"), ("width_scale", "5.0"))),
                score_threshold=float(one(nms, "score_threshold", where, "0.0")),
                iou_threshold=float(one(nms, "iou_threshold", where, "0.6")),
                max_detections_per_class=int(one(nms, "max_detections_per_class", where, "100")),
                max_total_detections=int(one(nms, "max_total_detections", where, "100")),
            )
        except ValueError as exc:
            raise PeacError(f"pipeline configuration: {exc}", path=where) from None

    def anchor_sizes(self, layer: int) -> list[tuple[float, float]]:
        """(width, height) of each anchor of a feature-map cell of ``layer``, in input pixels,
        in the order of the Object Detection API's SSD anchor generator (the predictor's order)."""
        n = self.num_layers
        scales = [self.min_scale + (self.max_scale - self.min_scale) * i / (n - 1) for i in range(n)] + [1.0]
        if layer == 0 and self.reduce_boxes_in_lowest_layer:
            specs = [(0.1, 1.0), (self.min_scale, 2.0), (self.min_scale, 0.5)]
        else:
            specs = [(scales[layer], ar) for ar in self.aspect_ratios]
            if self.interpolated_scale_aspect_ratio > 0:
                specs.append((math.sqrt(scales[layer] * scales[layer + 1]), self.interpolated_scale_aspect_ratio))
        side = min(self.width, self.height)
        return [(s * math.sqrt(ar) * side, s / math.sqrt(ar) * side) for s, ar in specs]

    def blob(self, image: np.ndarray) -> np.ndarray:
        """The network input of a BGR uint8 image, preprocessed as the graph's own Preprocessor
        does: resized to the fixed shape by ``resize_bilinear``, RGB, scaled to [-1, 1]."""
        resized = resize_bilinear(image, self.width, self.height)
        return cv2.dnn.blobFromImage(resized, 1 / 127.5, (self.width, self.height), (127.5, 127.5, 127.5), swapRB=True, crop=False)


def resize_bilinear(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """TensorFlow's ResizeBilinear with align_corners=False and no half-pixel centers (the
    op inside the Object Detection API's frozen graphs), in float32 as it computes: output
    pixel (i, j) interpolates the input at (i * H / height, j * W / width), the last row and
    column repeated past the edge; along x first, then y. (OpenCV's resize samples at
    half-pixel centers instead, a visible shift in the detector's scores.)"""
    img = np.asarray(image)
    h, w = img.shape[:2]
    c = img.shape[2] if img.ndim == 3 else 1
    x0, x1, fx = _lerp_axis(w, width)
    y0, y1, fy = _lerp_axis(h, height)
    # gather whole pixels of the (h, w * c) view: far faster than indexing the channel axis
    flat, ch = img.reshape(h, w * c), np.arange(c)
    left = np.take(flat, (x0[:, None] * c + ch).ravel(), axis=1).astype(np.float32)
    right = np.take(flat, (x1[:, None] * c + ch).ravel(), axis=1).astype(np.float32)
    right -= left
    right *= np.repeat(fx, c)
    left += right
    top, bottom = left[y0], left[y1]
    bottom -= top
    bottom *= fy[:, None]
    top += bottom
    return top.reshape((height, width, c) if img.ndim == 3 else (height, width))


def _lerp_axis(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    src = np.arange(n_out, dtype=np.float32) * np.float32(n_in / n_out)
    lo = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    return lo, np.minimum(lo + 1, n_in - 1), (src - lo).astype(np.float32)


# --- the text graph -----------------------------------------------------------------------
@dataclass
class Node:
    name: str
    op: str
    inputs: list[str]
    attrs: dict[str, Fields]

    def fields(self) -> Fields:
        out: Fields = [("name", _quote(self.name)), ("op", _quote(self.op))]
        out += [("input", _quote(i)) for i in self.inputs]
        out += [("attr", [("key", _quote(k)), ("value", self.attrs[k])]) for k in sorted(self.attrs)]
        return out


def read_graph_nodes(pb: str | Path) -> dict[str, Node]:
    """The nodes of a frozen TensorFlow graph (without tensor contents), through OpenCV's dump."""
    pb = Path(pb)
    with tempfile.TemporaryDirectory(prefix="peac-tfgraph-") as tmp:
        dump = Path(tmp) / "graph.pbtxt"
        try:
            cv2.dnn.writeTextGraph(str(pb), str(dump))
        except cv2.error as exc:
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV error"
            raise PeacError(f"not a readable frozen TensorFlow graph ({msg})", path=pb) from None
        fields = parse_text_proto(dump.read_text(encoding="utf-8", errors="replace"), where=pb)
    nodes = {}
    for key, node in fields:
        if key != "node" or not isinstance(node, list):
            continue  # e.g. the function ``library``
        attrs = {unquote(one(a, "key", pb)): one(a, "value", pb) for a in values(node, "attr")}
        name = unquote(one(node, "name", pb))
        nodes[name] = Node(name, unquote(one(node, "op", pb)), [unquote(i) for i in values(node, "input")], attrs)
    return nodes


def text_graph(pb: str | Path, config: SSDConfig, confidence_threshold: float) -> str:
    """The OpenCV text graph of the SSD frozen graph ``pb`` described by ``config``.

    ``confidence_threshold``: DetectionOutput drops boxes below it (the lowest score the
    detector reports)."""
    pb = Path(pb)
    nodes = read_graph_nodes(pb)
    placeholders = sorted(n.name for n in nodes.values() if n.op == "Placeholder")
    if len(placeholders) != 1 or PREPROCESSED not in nodes:
        raise PeacError(f"not an Object Detection API graph: {len(placeholders)} input placeholders, "
                        f"{'a' if PREPROCESSED in nodes else 'no'} {PREPROCESSED} node", path=pb)
    image = placeholders[0]

    def source(name: str) -> str:
        name = name.split(":")[0]
        while name in nodes and nodes[name].op == "Identity":
            name = nodes[name].inputs[0].split(":")[0]
        return image if name == PREPROCESSED else name

    heads = [(f"BoxPredictor_{i}/ClassPredictor", f"BoxPredictor_{i}/BoxEncodingPredictor") for i in range(config.num_layers)]
    for i, (cls_head, box_head) in enumerate(heads):
        k = len(config.anchor_sizes(i))
        for head, width in ((cls_head, k * (config.num_classes + 1)), (box_head, k * 4)):
            got = _conv_outputs(nodes, head, source, pb)
            if got != width:
                raise PeacError(f"{head} has {got} outputs; the configuration gives {k} anchors x "
                                f"{width // k} = {width} (num_classes {config.num_classes}, anchor generator)", path=pb)

    # the body, in the order a depth-first walk from the predictor outputs finishes its nodes
    body: list[Node] = [Node(image, "Placeholder", [], {})]
    done, stack = {image}, [f"{h}/BiasAdd" for pair in heads for h in pair][::-1]
    stack = [(n, False) for n in stack]
    while stack:
        name, expanded = stack.pop()
        if name in done:
            continue
        node = nodes.get(name)
        if node is None:
            raise PeacError(f"not the expected SSD graph: no node {name}", path=pb)
        if node.op == "Const":
            continue  # weights: OpenCV reads them from the frozen graph by name
        if node.op not in BODY_OPS:
            raise PeacError(f"not the expected SSD graph: node {name} is a {node.op}, which the SSD body has none of", path=pb)
        inputs = [source(i) for i in node.inputs if not i.startswith("^")]
        if expanded:
            attrs = {k: node.attrs[k] for k in BODY_ATTRS if k in node.attrs}
            if name.endswith("/BoxEncodingPredictor/Conv2D"):
                attrs["loc_pred_transposed"] = _bool(True)  # the API's box codes are y, x, h, w
            body.append(Node(name, node.op, inputs, attrs))
            done.add(name)
            continue
        stack.append((name, True))
        stack.extend((i, False) for i in reversed(inputs) if i not in done)

    body = _pad_one_pixel_maps(body, nodes, config, image, pb)
    head = _ssd_head(config, heads, image, confidence_threshold)
    lines = []
    for node in body + head:
        lines.append("node {")
        lines.extend(format_text_proto(node.fields(), 2))
        lines.append("}")
    return "\n".join(lines) + "\n"


def _conv_outputs(nodes: dict[str, Node], head: str, source, pb) -> int:
    conv = nodes.get(f"{head}/Conv2D")
    if conv is None or len(conv.inputs) < 2:
        raise PeacError(f"not the expected SSD graph: no {head}/Conv2D", path=pb)
    return _const_shape(nodes, source(conv.inputs[1]), pb)[-1]


def _const_shape(nodes: dict[str, Node], name: str, pb) -> list[int]:
    try:
        tensor = one(nodes[name].attrs["value"], "tensor")
        return [int(one(d, "size")) for d in values(one(tensor, "tensor_shape"), "dim")]
    except (KeyError, IndexError, PeacError, ValueError):
        raise PeacError(f"not the expected SSD graph: constant {name} has no readable shape", path=pb) from None


def _ints(fields: Fields | None) -> list[int]:
    return [int(v) for v in values(one(fields, "list"), "i")] if fields else []


def _pad_one_pixel_maps(body: list[Node], nodes: dict[str, Node], config: SSDConfig, image: str, pb) -> list[Node]:
    """Give every SAME convolution on a 1-pixel feature map its padding as explicit nodes.

    OpenCV 4.14's depthwise convolution reads outside a 1 x 1 input when it pads it (the
    last box predictor's 3 x 3 convolutions), so its scores came out wrong and changed
    from run to run. Padding first and convolving VALID computes the same numbers; a
    ReLU6 between the two keeps OpenCV from folding the padding back into the
    convolution, and is exact because the padded map is itself a ReLU6 output (in [0, 6])."""
    size = {image: (config.height, config.width)}
    out: list[Node] = []
    for node in body:
        if node.op == "Placeholder":
            out.append(node)
            continue
        if not node.inputs or node.inputs[0] not in size:
            raise PeacError(f"not the expected SSD graph: node {node.name} does not take a feature map first", path=pb)
        h, w = size[node.inputs[0]]
        if node.op in ("Conv2D", "DepthwiseConv2dNative"):
            kh, kw = _const_shape(nodes, node.inputs[1], pb)[:2]
            strides = _ints(node.attrs.get("strides")) or [1, 1, 1, 1]
            sh, sw = strides[1], strides[2]
            same = one(node.attrs.get("padding", []), "s", default='"SAME"') == '"SAME"'
            if same:
                oh, ow = -(-h // sh), -(-w // sw)
                if (h == 1 and kh > 1) or (w == 1 and kw > 1):
                    src = nodes.get(node.inputs[0])
                    if src is None or src.op != "Relu6":
                        raise PeacError(f"OpenCV DNN cannot run {node.name} (a padded convolution of a 1-pixel map "
                                        f"that does not follow a ReLU6)", path=pb)
                    ph, pw = max((oh - 1) * sh + kh - h, 0), max((ow - 1) * sw + kw - w, 0)
                    pads = [0, 0, ph // 2, ph - ph // 2, pw // 2, pw - pw // 2, 0, 0]
                    out.append(Node(f"{node.name}/explicit_pad/paddings", "Const", [], {"value": _tensor(pads, shape=(4, 2))}))
                    out.append(Node(f"{node.name}/explicit_pad", "Pad", [node.inputs[0], f"{node.name}/explicit_pad/paddings"], {}))
                    out.append(Node(f"{node.name}/explicit_pad/relu6", "Relu6", [f"{node.name}/explicit_pad"], {}))
                    size[f"{node.name}/explicit_pad/relu6"] = (h + ph, w + pw)
                    attrs = dict(node.attrs, padding=[("s", _quote("VALID"))])
                    node = Node(node.name, node.op, [f"{node.name}/explicit_pad/relu6"] + node.inputs[1:], attrs)
            else:
                oh, ow = -(-(h - kh + 1) // sh), -(-(w - kw + 1) // sw)
            size[node.name] = (oh, ow)
        else:
            size[node.name] = (h, w)
        out.append(node)
    return out


def _ssd_head(config: SSDConfig, heads, image: str, confidence_threshold: float) -> list[Node]:
    out = [Node("concat/axis_flatten", "Const", [], {"value": _tensor([-1])})]
    concat = {}
    for label, col in (("ClassPredictor", 0), ("BoxEncodingPredictor", 1)):
        flats = []
        for pair in heads:
            flats.append(Node(f"{pair[col]}/BiasAdd/Flatten", "Flatten", [f"{pair[col]}/BiasAdd"], {}))
        out += flats
        concat[label] = f"{label}/concat"
        out.append(Node(concat[label], "ConcatV2", [f.name for f in flats] + ["concat/axis_flatten"], {}))
    y_scale, x_scale, h_scale, w_scale = config.box_scales
    priors = []
    for i, (_, box_head) in enumerate(heads):
        sizes = config.anchor_sizes(i)
        priors.append(Node(f"PriorBox_{i}", "PriorBox", [f"{box_head}/BiasAdd", image], {
            "flip": _bool(False), "clip": _bool(False),
            "width": _tensor([w for w, _ in sizes]), "height": _tensor([h for _, h in sizes]),
            # OpenCV's order is x, y, w, h once the box predictor's outputs are transposed
            "variance": _tensor([1 / x_scale, 1 / y_scale, 1 / w_scale, 1 / h_scale]),
        }))
    out += priors
    out.append(Node("PriorBox/concat", "ConcatV2", [p.name for p in priors] + ["concat/axis_flatten"], {}))
    out.append(Node("ClassPredictor/concat3d/shape", "Const", [], {"value": _tensor([0, -1, config.num_classes + 1])}))
    out.append(Node("ClassPredictor/concat3d", "Reshape", ["ClassPredictor/concat", "ClassPredictor/concat3d/shape"], {}))
    out.append(Node("ClassPredictor/concat/sigmoid", "Sigmoid", ["ClassPredictor/concat3d"], {}))
    out.append(Node("ClassPredictor/concat/sigmoid/Flatten", "Flatten", ["ClassPredictor/concat/sigmoid"], {}))
    out.append(Node("detection_out", "DetectionOutput",
                    ["BoxEncodingPredictor/concat", "ClassPredictor/concat/sigmoid/Flatten", "PriorBox/concat"], {
        "num_classes": _int(config.num_classes + 1), "share_location": _bool(True), "background_label_id": _int(0),
        "nms_threshold": _float(config.iou_threshold), "top_k": _int(-1),  # NMS sees every box, as the API does
        "keep_top_k": _int(config.max_total_detections), "code_type": [("s", _quote("CENTER_SIZE"))],
        "confidence_threshold": _float(max(config.score_threshold, confidence_threshold)),
        "clip": _bool(False),  # NMS on the boxes as decoded; the API clips them to the image afterwards
    }))
    return out


def _quote(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _num(v: float) -> str:
    return repr(float(v))


def _bool(v: bool) -> Fields:
    return [("b", "true" if v else "false")]


def _int(v: int) -> Fields:
    return [("i", str(int(v)))]


def _float(v: float) -> Fields:
    return [("f", _num(v))]


def _tensor(vals: list, shape: tuple[int, ...] | None = None) -> Fields:
    ints = all(isinstance(v, int) for v in vals)
    return [("tensor", [
        ("dtype", "DT_INT32" if ints else "DT_FLOAT"),
        ("tensor_shape", [("dim", [("size", str(n))]) for n in (shape or (len(vals),))]),
        *[("int_val" if ints else "float_val", str(v) if ints else _num(v)) for v in vals],
    ])]
