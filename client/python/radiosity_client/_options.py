# File: _options.py
# Keyword arguments to protobuf requests, by field name. solve(**options) accepts every
# field of StartSolveRequest, SolveOptions and StoppingRule by its proto name (seed,
# estimator, policy, max_paths, predict, ...), read from the generated descriptors so
# that a field added to the API is accepted without a change here. Enums take their value
# name without the type's prefix ("gathering" for ESTIMATOR_GATHERING); messages take a
# dict of their fields or a message. An unknown name is a TypeError and a bad value a
# ValueError or TypeError, each naming the option, before anything is sent.


def _enum_prefix(enum_type):
    # ESTIMATOR_, STARTS_, EXPORT_FORMAT_ ...: the upper-case type name, words split by _.
    name = enum_type.name
    out = []
    for k, ch in enumerate(name):
        if ch.isupper() and k > 0 and not name[k - 1].isupper():
            out.append("_")
        out.append(ch.upper())
    return "".join(out) + "_"


def enum_names(enum_type):
    """The short names an enum accepts ("shooting", "gathering"), UNSPECIFIED left out."""
    prefix = _enum_prefix(enum_type)
    names = []
    for value in enum_type.values:
        short = value.name[len(prefix):] if value.name.startswith(prefix) else value.name
        if short != "UNSPECIFIED":
            names.append(short.lower())
    return names


def enum_value(enum_type, value, what):
    """The number of an enum value given by short name, full name or number."""
    if isinstance(value, bool):
        raise TypeError(f"{what}: expected one of {enum_names(enum_type)}, got {value!r}")
    if isinstance(value, int):
        if enum_type.values_by_number.get(value) is None:
            raise ValueError(f"{what}: unknown value {value}; "
                             f"expected one of {enum_names(enum_type)}")
        return value
    if not isinstance(value, str):
        raise TypeError(f"{what}: expected one of {enum_names(enum_type)}, got {value!r}")
    prefix = _enum_prefix(enum_type)
    key = value.strip().upper().replace("-", "_")
    for candidate in (key, prefix + key):
        found = enum_type.values_by_name.get(candidate)
        if found is not None and not candidate.endswith("_UNSPECIFIED"):
            return found.number
    raise ValueError(f"{what}: unknown value {value!r}; "
                     f"expected one of {enum_names(enum_type)}")


def _shorthand(field, value):
    # The forms a user writes most: a policy as its spec string or a per-patch alpha
    # array; adaptive=True.
    name = field.message_type.full_name
    if name == "radiosity.v1.SurvivalPolicy":
        if isinstance(value, str):
            return {"spec": value}
        if not isinstance(value, (dict, bytes)) and hasattr(value, "__len__"):
            return {"alpha": [float(a) for a in value]}
    if name == "radiosity.v1.AdaptiveElements" and isinstance(value, bool):
        return {"enabled": value}
    return value


def set_field(message, field, value, what):
    """Sets one field of `message` from a Python value; raises naming `what`."""
    if field.message_type is not None and field.label != field.LABEL_REPEATED:
        value = _shorthand(field, value)
        target = getattr(message, field.name)
        if isinstance(value, type(target)):
            target.CopyFrom(value)
        elif isinstance(value, dict):
            target.SetInParent()
            set_fields(target, value, what + ".")
        else:
            raise TypeError(f"{what}: expected a dict of {field.message_type.name} fields, "
                            f"got {value!r}")
        return
    if field.label == field.LABEL_REPEATED:
        if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
            raise TypeError(f"{what}: expected a sequence, got {value!r}")
        items = list(value)
        if field.enum_type is not None:
            items = [enum_value(field.enum_type, v, what) for v in items]
        container = getattr(message, field.name)
        del container[:]
        try:
            container.extend(items)
        except (TypeError, ValueError) as e:
            raise type(e)(f"{what}: {e}") from None
        return
    if field.enum_type is not None:
        value = enum_value(field.enum_type, value, what)
    elif field.type == field.TYPE_BOOL:
        if not isinstance(value, bool):
            raise TypeError(f"{what}: expected True or False, got {value!r}")
    elif field.type in (field.TYPE_DOUBLE, field.TYPE_FLOAT):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{what}: expected a number, got {value!r}")
        value = float(value)
    elif field.cpp_type in (field.CPPTYPE_INT32, field.CPPTYPE_INT64, field.CPPTYPE_UINT32,
                            field.CPPTYPE_UINT64):
        if isinstance(value, bool) or not isinstance(value, int):
            # numpy integers have __index__; floats with a fraction do not.
            if hasattr(value, "__index__"):
                value = value.__index__()
            else:
                raise TypeError(f"{what}: expected a whole number, got {value!r}")
    try:
        setattr(message, field.name, value)
    except (TypeError, ValueError) as e:
        # Out of range for the field's type (a negative count, a seed above 2^64).
        raise ValueError(f"{what}: {value!r} does not fit ({e})") from None


def set_fields(message, values, prefix=""):
    """Sets fields of `message` from a dict by their proto names."""
    fields = message.DESCRIPTOR.fields_by_name
    for name, value in values.items():
        field = fields.get(name)
        if field is None:
            raise TypeError(f"unknown option '{prefix}{name}'; {message.DESCRIPTOR.name} "
                            f"has {sorted(fields)}")
        if value is None:
            continue
        set_field(message, field, value, prefix + name)


def start_option_fields(request_type):
    """Every option solve() accepts: name -> (path of submessage fields, field), from the
    request's own scalar fields and those of its message fields (options, stopping)."""
    table = {}
    for field in request_type.DESCRIPTOR.fields:
        if field.name == "scene_id":
            continue
        if (field.message_type is not None and field.label != field.LABEL_REPEATED and
                field.message_type.full_name in ("radiosity.v1.SolveOptions",
                                                 "radiosity.v1.StoppingRule")):
            for sub in field.message_type.fields:
                table[sub.name] = (field.name, sub)
        else:
            table[field.name] = (None, field)
    return table


def build_start_request(request_type, scene_id, options):
    """A StartSolveRequest for `scene_id` from solve()'s keyword arguments."""
    request = request_type(scene_id=scene_id)
    table = start_option_fields(request_type)
    for name, value in options.items():
        entry = table.get(name)
        if entry is None:
            raise TypeError(f"solve() got an unknown option '{name}'; the options are "
                            f"{sorted(table)}")
        if value is None:
            continue
        parent, field = entry
        target = getattr(request, parent) if parent else request
        set_field(target, field, value, name)
    return request


__all__ = ["build_start_request", "enum_names", "enum_value", "set_fields",
           "start_option_fields"]
