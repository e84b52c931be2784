//! The sample definitions for other languages, generated from the Rust
//! types (`anticipate headers --lang c|python`), so that nobody copies a
//! layout by hand: field names, order and types come from the types'
//! serde description (traced with `serde-reflection`), the comments from
//! their doc comments (their JSON schema), the iceoryx2 payload type names
//! from the types themselves, and every size and offset is asserted where
//! the other language compiles or loads it.

use crate::ipc::{self, PayloadName};
use crate::samples::{
    ENCODING_MONO8, ENCODING_RGB8, FLAG_BALL_NOT_FOUND, FLAG_DEADLINE_MISSED, FLAG_INPUT_MISSING,
    FLAG_INPUT_REJECTED, FLAG_LAST_TICK, FLAG_NOT_MEASURED, FrameHeader, Header,
};
use crate::topics;
use serde_reflection::{ContainerFormat, Format, Named, Tracer, TracerConfig};
use std::fmt::Write;

/// A language the definitions are generated for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Lang {
    /// A C header (C11): structs, static size and offset asserts, constants.
    C,
    /// A Python module of `ctypes` structures with `type_name()`, as
    /// iceoryx2's Python binding expects.
    Python,
}

/// One primitive field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Prim {
    U32,
    U64,
    F64,
}

impl Prim {
    fn size(self) -> usize {
        match self {
            Self::U32 => 4,
            Self::U64 | Self::F64 => 8,
        }
    }
    fn c(self) -> &'static str {
        match self {
            Self::U32 => "uint32_t",
            Self::U64 => "uint64_t",
            Self::F64 => "double",
        }
    }
    fn ctypes(self) -> &'static str {
        match self {
            Self::U32 => "ctypes.c_uint32",
            Self::U64 => "ctypes.c_uint64",
            Self::F64 => "ctypes.c_double",
        }
    }
}

/// A field's type: a primitive, an array of one, or the common header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Prim(Prim, Option<usize>),
    Header,
}

/// One field, laid out as `#[repr(C)]` (and C) lay it out.
#[derive(Debug, Clone)]
struct Field {
    name: String,
    kind: Kind,
    offset: usize,
    doc: String,
}

/// One sample type.
#[derive(Debug, Clone)]
struct Def {
    rust: &'static str,
    type_name: &'static str,
    topic: Option<&'static str>,
    /// The topic whose iceoryx2 user header this type is (`frame`: its
    /// payload is a slice of bytes), rather than a payload of its own.
    user_header_of: Option<&'static str>,
    doc: String,
    fields: Vec<Field>,
    size: usize,
}

const HEADER_SIZE: usize = std::mem::size_of::<Header>();

fn prim(f: &Format) -> Result<Prim, String> {
    match f {
        Format::U32 => Ok(Prim::U32),
        Format::U64 => Ok(Prim::U64),
        Format::F64 => Ok(Prim::F64),
        other => Err(format!("unsupported field format {other:?}")),
    }
}

fn kind(f: &Format) -> Result<Kind, String> {
    match f {
        Format::TypeName(n) if n == "Header" => Ok(Kind::Header),
        Format::TupleArray { content, size } => Ok(Kind::Prim(prim(content)?, Some(*size))),
        other => Ok(Kind::Prim(prim(other)?, None)),
    }
}

fn size_align(k: Kind) -> (usize, usize) {
    match k {
        Kind::Header => (HEADER_SIZE, 8),
        Kind::Prim(p, n) => (p.size() * n.unwrap_or(1), p.size()),
    }
}

/// The doc comments of a type and its fields, from its JSON schema.
fn docs<T: schemars::JsonSchema>() -> (String, serde_json::Value) {
    let schema = serde_json::to_value(schemars::schema_for!(T)).unwrap_or_default();
    let doc = schema["description"]
        .as_str()
        .unwrap_or_default()
        .to_owned();
    (doc, schema["properties"].clone())
}

fn def<T: PayloadName + serde::de::DeserializeOwned + schemars::JsonSchema>(
    rust: &'static str,
    topic: Option<&'static str>,
) -> Result<Def, String> {
    let mut tracer = Tracer::new(TracerConfig::default());
    tracer
        .trace_simple_type::<T>()
        .map_err(|e| format!("{rust}: {e}"))?;
    let registry = tracer.registry().map_err(|e| format!("{rust}: {e}"))?;
    // serde names the container by the Rust type's name (the schema may be renamed).
    let Some(ContainerFormat::Struct(named)) = registry.get(rust) else {
        return Err(format!("{rust} is not a struct"));
    };
    let (doc, props) = docs::<T>();
    let (mut offset, mut fields) = (0usize, Vec::new());
    for Named { name, value } in named {
        let k = kind(value).map_err(|e| format!("{rust}.{name}: {e}"))?;
        let (size, align) = size_align(k);
        offset = offset.next_multiple_of(align);
        let doc = props[name.as_str()]["description"]
            .as_str()
            .unwrap_or_default()
            .to_owned();
        fields.push(Field {
            name: name.clone(),
            kind: k,
            offset,
            doc,
        });
        offset += size;
    }
    let size = offset.next_multiple_of(8);
    if size != std::mem::size_of::<T>() {
        return Err(format!(
            "{rust}: laid out as {size} bytes, the Rust type has {}",
            std::mem::size_of::<T>()
        ));
    }
    Ok(Def {
        rust,
        type_name: T::payload_name(),
        topic,
        user_header_of: None,
        doc,
        fields,
        size,
    })
}

/// Every sample type, the header first, then the topics in the registry's
/// order, then the frame's header.
fn defs() -> Result<Vec<Def>, String> {
    struct Defs(Vec<Result<Def, String>>);
    impl topics::Visit for Defs {
        fn topic<T: crate::topics::Topic>(&mut self, rust_name: &'static str) {
            let topic = topics::ALL.iter().copied().find(|x| *x == T::NAME);
            self.0.push(def::<T>(rust_name, topic));
        }
    }
    let mut defs = Defs(vec![def::<Header>("Header", None)]);
    topics::visit(&mut defs);
    defs.0
        .push(def::<FrameHeader>("FrameHeader", None).map(|d| Def {
            user_header_of: Some(topics::FRAME),
            ..d
        }));
    defs.0.into_iter().collect()
}

/// What a foreign reader or writer of `frame` is told beside the layout.
fn frame_note(t: &str) -> String {
    format!(
        "iceoryx2 user header of topic \"{t}\" (service \"<namespace>/{t}\"), whose payload is a slice of bytes (u8): the pixels, stride * height of them, rows top to bottom"
    )
}

/// The constants every foreign process needs besides the layouts.
fn constants() -> Vec<(&'static str, u64, &'static str)> {
    vec![
        (
            "FLAG_INPUT_REJECTED",
            u64::from(FLAG_INPUT_REJECTED),
            "header flag: the producer rejected its input and repeats its last good output",
        ),
        (
            "FLAG_DEADLINE_MISSED",
            u64::from(FLAG_DEADLINE_MISSED),
            "header flag (drive): u(k - 1) was late and the previous control was held",
        ),
        (
            "FLAG_LAST_TICK",
            u64::from(FLAG_LAST_TICK),
            "header flag: the last tick of the run",
        ),
        (
            "FLAG_BALL_NOT_FOUND",
            u64::from(FLAG_BALL_NOT_FOUND),
            "header flag (measured): the tracker did not find the ball; x is extrapolated",
        ),
        (
            "FLAG_NOT_MEASURED",
            u64::from(FLAG_NOT_MEASURED),
            "header flag (percept, adaptive): x_tau is not a measurement (the ball lost); nothing learnt or detected",
        ),
        (
            "FLAG_INPUT_MISSING",
            u64::from(FLAG_INPUT_MISSING),
            "header flag (percept, adaptive; real time): the input had not come; the last good output repeated (INPUT_REJECTED set too)",
        ),
        (
            "MAX_SUBSCRIBERS",
            ipc::MAX_SUBSCRIBERS as u64,
            "publish-subscribe: most subscribers per topic",
        ),
        (
            "MAX_PUBLISHERS",
            ipc::MAX_PUBLISHERS as u64,
            "publish-subscribe: most publishers per topic",
        ),
        ("MAX_NODES", ipc::MAX_NODES as u64, "most nodes per service"),
        (
            "EVENT_MAX_LISTENERS",
            ipc::EVENT_MAX_LISTENERS as u64,
            "event service beside each topic: most listeners",
        ),
        (
            "EVENT_MAX_NOTIFIERS",
            ipc::EVENT_MAX_NOTIFIERS as u64,
            "event service beside each topic: most notifiers",
        ),
        (
            "ENCODING_MONO8",
            u64::from(ENCODING_MONO8),
            "frame encoding: one byte of grey a pixel",
        ),
        (
            "ENCODING_RGB8",
            u64::from(ENCODING_RGB8),
            "frame encoding: three bytes a pixel, red, green, blue",
        ),
        (
            "FRAME_BUFFER",
            ipc::FRAME_BUFFER as u64,
            "frame topic: subscriber buffer (frames)",
        ),
        (
            "FRAME_SUBSCRIBERS",
            ipc::FRAME_SUBSCRIBERS as u64,
            "frame topic: most subscribers",
        ),
        (
            "FRAME_BORROWED",
            ipc::FRAME_BORROWED as u64,
            "frame topic: most frames a subscriber holds at once",
        ),
        (
            "FRAME_MAX_BYTES",
            anticipate_model::camera::MAX_FRAME_BYTES,
            "frame topic: the largest frame, bytes",
        ),
    ]
}

const GENERATED: &str = "Generated by `anticipate headers` from the Rust sample types (shared/anticipate-contract/src/samples.rs); do not edit. See docs/topics.md.";

/// The definitions in `lang`.
pub fn generate(lang: Lang) -> Result<String, String> {
    let defs = defs()?;
    Ok(match lang {
        Lang::C => c(&defs),
        Lang::Python => python(&defs),
    })
}

fn comment_lines(doc: &str) -> impl Iterator<Item = &str> {
    doc.lines().map(str::trim).filter(|l| !l.is_empty())
}

fn c(defs: &[Def]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "/* {GENERATED} */");
    s.push_str("#ifndef ANTICIPATE_SAMPLES_H\n#define ANTICIPATE_SAMPLES_H\n\n#include <stddef.h>\n#include <stdint.h>\n\n#ifdef __cplusplus\n#define _Static_assert static_assert\n#define _Alignof alignof\n#endif\n\n");
    for (name, v, doc) in constants() {
        let _ = writeln!(s, "/* {doc} */\n#define ANTICIPATE_{name} {v}u");
    }
    let _ = writeln!(
        s,
        "/* subscriber buffer of every topic: ANTICIPATE_BUFFER_FOR_DELAY(delay_ticks) samples */\n#define ANTICIPATE_BUFFER_FOR_DELAY(d) ((2u * (d) + 64u) > 256u ? (2u * (d) + 64u) : 256u)\n"
    );
    for d in defs {
        s.push_str("/*\n");
        for l in comment_lines(&d.doc) {
            let _ = writeln!(s, " * {l}");
        }
        match d.user_header_of {
            Some(t) => {
                let _ = writeln!(s, " * {}", frame_note(t));
                let _ = writeln!(s, " * iceoryx2 user header type name: \"{}\"", d.type_name);
            }
            None => {
                let _ = writeln!(s, " * iceoryx2 payload type name: \"{}\"", d.type_name);
            }
        }
        if let Some(t) = d.topic {
            let _ = writeln!(
                s,
                " * topic: \"{t}\" (iceoryx2 service \"<namespace>/{t}\")"
            );
        }
        let _ = writeln!(s, " */\ntypedef struct anticipate_{0} {{", d.rust);
        for f in &d.fields {
            let (ty, arr) = match f.kind {
                Kind::Header => ("anticipate_Header".to_owned(), String::new()),
                Kind::Prim(p, n) => (
                    p.c().to_owned(),
                    n.map_or_else(String::new, |n| format!("[{n}]")),
                ),
            };
            let doc = comment_lines(&f.doc).collect::<Vec<_>>().join(" ");
            let _ = writeln!(s, "    {ty} {}{arr}; /* {doc} */", f.name);
        }
        let _ = writeln!(s, "}} anticipate_{};", d.rust);
        let _ = writeln!(
            s,
            "_Static_assert(sizeof(anticipate_{0}) == {1}, \"anticipate_{0} must be {1} bytes\");\n_Static_assert(_Alignof(anticipate_{0}) == 8, \"anticipate_{0} must be 8-byte aligned\");",
            d.rust, d.size
        );
        for f in &d.fields {
            let _ = writeln!(
                s,
                "_Static_assert(offsetof(anticipate_{0}, {1}) == {2}, \"anticipate_{0}.{1} must be at offset {2}\");",
                d.rust, f.name, f.offset
            );
        }
        let _ = writeln!(
            s,
            "#define ANTICIPATE_TYPE_NAME_{} \"{}\"",
            d.rust.to_uppercase(),
            d.type_name
        );
        if let Some(t) = d.topic.or(d.user_header_of) {
            let _ = writeln!(
                s,
                "#define ANTICIPATE_TOPIC_{} \"{t}\"",
                d.rust.to_uppercase()
            );
        }
        s.push('\n');
    }
    s.push_str("#endif /* ANTICIPATE_SAMPLES_H */\n");
    s
}

fn python(defs: &[Def]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\"\"\"The anticipate pipeline's samples as ctypes structures.\n\n{GENERATED}\n\"\"\"\n\nimport ctypes\n"
    );
    for (name, v, doc) in constants() {
        let _ = writeln!(s, "{name} = {v}  # {doc}");
    }
    s.push_str("\n\ndef buffer_for_delay(delay_ticks: int) -> int:\n    \"\"\"The subscriber buffer (samples) of every topic for a perception delay.\"\"\"\n    return max(256, 2 * delay_ticks + 64)\n");
    for d in defs {
        let _ = writeln!(s, "\n\nclass {}(ctypes.Structure):", d.rust);
        let doc: Vec<&str> = comment_lines(&d.doc).collect();
        let _ = writeln!(
            s,
            "    \"\"\"{}\n\n    {}\n    \"\"\"\n",
            doc.join("\n    "),
            match d.user_header_of {
                Some(t) => format!(
                    "{};\n    iceoryx2 user header type name: {}",
                    frame_note(t),
                    d.type_name
                ),
                None => format!(
                    "iceoryx2 payload type name: {}{}",
                    d.type_name,
                    d.topic
                        .map_or_else(String::new, |t| format!("; topic \"{t}\""))
                ),
            }
        );
        s.push_str("    _fields_ = [\n");
        for f in &d.fields {
            let ty = match f.kind {
                Kind::Header => "Header".to_owned(),
                Kind::Prim(p, None) => p.ctypes().to_owned(),
                Kind::Prim(p, Some(n)) => format!("{} * {n}", p.ctypes()),
            };
            let doc = comment_lines(&f.doc).collect::<Vec<_>>().join(" ");
            let _ = writeln!(s, "        (\"{}\", {ty}),  # {doc}", f.name);
        }
        let _ = writeln!(
            s,
            "    ]\n\n    @staticmethod\n    def type_name() -> str:\n        \"\"\"The iceoryx2 payload type name (iceoryx2.get_type_name uses it).\"\"\"\n        return \"{}\"",
            d.type_name
        );
    }
    s.push_str("\n\n");
    let topics: Vec<String> = defs
        .iter()
        .filter_map(|d| d.topic.map(|t| format!("    \"{t}\": {},", d.rust)))
        .collect();
    let _ = writeln!(
        s,
        "TOPICS = {{\n{}\n}}\n\"\"\"Every topic's sample type, by topic name (`frame` aside: FRAME_TOPIC).\"\"\"\n\nFRAME_TOPIC = \"{}\"\n\"\"\"The topic of camera frames: a slice of bytes with a FrameHeader as its user header.\"\"\"\n",
        topics.join("\n"),
        topics::FRAME
    );
    for d in defs {
        let _ = writeln!(
            s,
            "assert ctypes.sizeof({0}) == {1}, \"{0} must be {1} bytes\"",
            d.rust, d.size
        );
        for f in &d.fields {
            let _ = writeln!(
                s,
                "assert {0}.{1}.offset == {2}, \"{0}.{1} must be at offset {2}\"",
                d.rust, f.name, f.offset
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_layout_matches_the_rust_types() {
        let defs = defs().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(defs.len(), 2 + topics::ALL.len());
        let frame = defs.last().unwrap_or_else(|| panic!("no defs"));
        assert_eq!(
            (frame.type_name, frame.user_header_of, frame.size),
            ("anticipate::FrameHeader", Some("frame"), 80)
        );
        let drive = &defs[1];
        assert_eq!(drive.type_name, "anticipate::DriveState");
        let names: Vec<&str> = drive.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["header", "x", "u_applied"]);
        assert_eq!(drive.fields[1].offset, HEADER_SIZE);
        assert!(!drive.fields[1].doc.is_empty());
    }

    #[test]
    fn both_languages_name_every_topic_and_type() {
        for lang in [Lang::C, Lang::Python] {
            let text = generate(lang).unwrap_or_else(|e| panic!("{e}"));
            for t in topics::ALL.iter().chain([&topics::FRAME]) {
                assert!(text.contains(&format!("\"{t}\"")), "{lang:?} lacks {t}");
            }
            assert!(text.contains("anticipate::GroundTruth"));
            assert!(
                text.contains("user header type name: \"anticipate::FrameHeader\"")
                    || text.contains("user header type name: anticipate::FrameHeader"),
                "{lang:?}"
            );
            assert!(
                text.contains("FRAME_MAX_BYTES") && text.contains("\"frame\""),
                "{lang:?}"
            );
        }
    }
}
