//! Parameter values between RON and [`ParamValue`]: reading checks each value
//! against its [`ParamKind`] (so a graph that loads is well typed), writing
//! gives the one canonical text form that the round-trip test relies on.

use std::collections::BTreeMap;

use rilievo_nodes::{ParamKind, ParamValue};

/// Converts a RON value to a parameter of `kind`, checking its range.
/// The error says what was given and what is accepted.
pub fn from_ron(kind: &ParamKind, v: &ron::Value) -> Result<ParamValue, String> {
    let value = convert(kind, v)?;
    kind.check(&value)?;
    Ok(value)
}

fn number(v: &ron::Value) -> Option<f64> {
    match v {
        ron::Value::Number(n) => Some(n.into_f64()),
        _ => None,
    }
}

fn integer(n: &ron::Number) -> Option<i64> {
    use ron::Number as N;
    match *n {
        N::I8(v) => Some(v.into()),
        N::I16(v) => Some(v.into()),
        N::I32(v) => Some(v.into()),
        N::I64(v) => Some(v),
        N::U8(v) => Some(v.into()),
        N::U16(v) => Some(v.into()),
        N::U32(v) => Some(v.into()),
        N::U64(v) => i64::try_from(v).ok(),
        _ => None,
    }
}

fn describe(v: &ron::Value) -> String {
    match v {
        ron::Value::Bool(b) => format!("{b}"),
        ron::Value::Char(c) => format!("'{c}'"),
        ron::Value::Map(_) => "a map".into(),
        ron::Value::Number(n) => format!("{}", n.into_f64()),
        ron::Value::Option(_) => "an option".into(),
        ron::Value::String(s) => format!("\"{s}\""),
        ron::Value::Bytes(_) => "bytes".into(),
        ron::Value::Seq(s) => format!("a sequence of {}", s.len()),
        ron::Value::Unit => "()".into(),
    }
}

fn convert(kind: &ParamKind, v: &ron::Value) -> Result<ParamValue, String> {
    let bad = || format!("expects {}, got {}", kind.accepted(), describe(v));
    Ok(match kind {
        ParamKind::Float { .. } => ParamValue::Float(number(v).ok_or_else(bad)?),
        ParamKind::Int { .. } => match v {
            ron::Value::Number(n) => ParamValue::Int(integer(n).ok_or_else(bad)?),
            _ => return Err(bad()),
        },
        ParamKind::Bool { .. } => match v {
            ron::Value::Bool(b) => ParamValue::Bool(*b),
            _ => return Err(bad()),
        },
        ParamKind::Choice { .. } | ParamKind::Text { .. } | ParamKind::Path => match v {
            ron::Value::String(s) => ParamValue::Text(s.clone()),
            _ => return Err(bad()),
        },
        ParamKind::Point { .. } => match v {
            ron::Value::Seq(s) if s.len() == 2 => {
                let x = number(&s[0]).ok_or_else(bad)?;
                let y = number(&s[1]).ok_or_else(bad)?;
                ParamValue::Point([x, y])
            }
            _ => return Err(bad()),
        },
        ParamKind::Points => match v {
            ron::Value::Seq(s) => {
                let mut out = Vec::with_capacity(s.len());
                for (i, e) in s.iter().enumerate() {
                    match e {
                        ron::Value::Seq(p) if p.len() == 2 => {
                            let x = number(&p[0]);
                            let y = number(&p[1]);
                            match (x, y) {
                                (Some(x), Some(y)) => out.push([x, y]),
                                _ => return Err(format!("point {i}: {}", bad())),
                            }
                        }
                        _ => return Err(format!("point {i}: {}", bad())),
                    }
                }
                ParamValue::Points(out)
            }
            _ => return Err(bad()),
        },
        ParamKind::Vec3 { .. } => match v {
            ron::Value::Seq(s) if s.len() == 3 => {
                let mut out = [0.0; 3];
                for (o, e) in out.iter_mut().zip(s) {
                    *o = number(e).ok_or_else(bad)?;
                }
                ParamValue::Vec3(out)
            }
            _ => return Err(bad()),
        },
        ParamKind::Map { value } => match v {
            ron::Value::Map(m) => {
                let mut out = BTreeMap::new();
                for (k, e) in m.iter() {
                    let ron::Value::String(key) = k else {
                        return Err(format!(
                            "expects segment names as map keys (strings), got {}",
                            describe(k)
                        ));
                    };
                    let e = convert(value, e).map_err(|m| format!("entry \"{key}\" {m}"))?;
                    out.insert(key.clone(), e);
                }
                ParamValue::Map(out)
            }
            _ => return Err(bad()),
        },
    })
}

/// A float in RON's canonical form here: shortest round-trip digits, always
/// with a decimal point so it reads back as a float.
pub fn float_text(v: f64) -> String {
    let v = if v == 0.0 { 0.0 } else { v };
    let s = format!("{v}");
    if s.contains(['.', 'e', 'E', 'N', 'i']) {
        s
    } else {
        format!("{s}.0")
    }
}

/// A RON string literal.
pub fn string_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The canonical RON text of a parameter value (maps inline).
pub fn to_text(v: &ParamValue) -> String {
    match v {
        ParamValue::Float(f) => float_text(*f),
        ParamValue::Int(i) => i.to_string(),
        ParamValue::Bool(b) => b.to_string(),
        ParamValue::Text(t) => string_text(t),
        ParamValue::Point([x, y]) => format!("({}, {})", float_text(*x), float_text(*y)),
        ParamValue::Vec3([x, y, z]) => format!(
            "({}, {}, {})",
            float_text(*x),
            float_text(*y),
            float_text(*z)
        ),
        ParamValue::Points(ps) => {
            let items: Vec<String> = ps
                .iter()
                .map(|[x, y]| format!("({}, {})", float_text(*x), float_text(*y)))
                .collect();
            format!("[{}]", items.join(", "))
        }
        ParamValue::Map(m) => {
            if m.is_empty() {
                return "{}".into();
            }
            let items: Vec<String> = m
                .iter()
                .map(|(k, v)| format!("{}: {}", string_text(k), to_text(v)))
                .collect();
            format!("{{ {} }}", items.join(", "))
        }
    }
}

/// Parses the RON text of a value given on the command line for a
/// parameter of `kind`. Text-like kinds also accept a bare word, so
/// `--set vp.mode=manual` needs no shell quoting.
pub fn from_cli_text(kind: &ParamKind, text: &str) -> Result<ParamValue, String> {
    let text_like = matches!(
        kind,
        ParamKind::Choice { .. } | ParamKind::Text { .. } | ParamKind::Path
    );
    match ron::from_str::<ron::Value>(text) {
        Ok(v @ ron::Value::String(_)) => from_ron(kind, &v),
        _ if text_like => {
            let v = ParamValue::Text(text.to_string());
            kind.check(&v)?;
            Ok(v)
        }
        Ok(ron::Value::Unit) if text.trim() != "()" => {
            Err(format!("expects {}, got `{text}`", kind.accepted()))
        }
        Ok(v) => from_ron(kind, &v),
        Err(e) => Err(format!(
            "value `{text}` is not valid RON ({}); it expects {}",
            e.code,
            kind.accepted()
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FLOAT: ParamKind = ParamKind::Float {
        default: 0.5,
        min: 0.0,
        max: 1.0,
        unit: "",
    };
    const CHOICE: ParamKind = ParamKind::Choice {
        default: "a",
        choices: &["a", "b"],
    };

    fn parse(kind: &ParamKind, text: &str) -> Result<ParamValue, String> {
        from_ron(kind, &ron::from_str(text).unwrap())
    }

    #[test]
    fn numbers_accept_integers_for_floats() {
        assert_eq!(parse(&FLOAT, "1"), Ok(ParamValue::Float(1.0)));
        assert!(parse(&FLOAT, "2.5").unwrap_err().contains("[0, 1]"));
    }

    #[test]
    fn points_and_maps() {
        let p = ParamKind::Point { default: [0.0; 2] };
        assert_eq!(parse(&p, "(3, 4.5)"), Ok(ParamValue::Point([3.0, 4.5])));
        let m = ParamKind::Map { value: &CHOICE };
        let v = parse(&m, r#"{"sky": "b"}"#).unwrap();
        assert_eq!(to_text(&v), r#"{ "sky": "b" }"#);
        let e = parse(&m, r#"{"sky": "c"}"#).unwrap_err();
        assert!(e.contains("entry `sky`"), "{e}");
    }

    #[test]
    fn points_lists_read_and_write_back() {
        let k = ParamKind::Points;
        let v = parse(&k, "[(1, 2.5), (3.0, -4)]").unwrap();
        assert_eq!(v, ParamValue::Points(vec![[1.0, 2.5], [3.0, -4.0]]));
        assert_eq!(to_text(&v), "[(1.0, 2.5), (3.0, -4.0)]");
        assert_eq!(parse(&k, &to_text(&v)).unwrap(), v);
        assert_eq!(parse(&k, "[]").unwrap(), ParamValue::Points(vec![]));
        let e = parse(&k, "[(1, 2), (3)]").unwrap_err();
        assert!(e.contains("point 1"), "{e}");
        assert!(parse(&k, "(1, 2)").is_err());
        let m = ParamKind::Map {
            value: &ParamKind::Points,
        };
        let v = parse(&m, r#"{"st_peter": [(0, 0), (10, 0), (5, 8)]}"#).unwrap();
        assert_eq!(parse(&m, &to_text(&v)).unwrap(), v);
    }

    #[test]
    fn canonical_text_reads_back() {
        let values = [
            ParamValue::Float(0.1),
            ParamValue::Float(3.0),
            ParamValue::Float(-0.0),
            ParamValue::Float(1e-9),
            ParamValue::Point([1.0, -2.25]),
        ];
        for v in values {
            let kind = match v {
                ParamValue::Point(_) => ParamKind::Point { default: [0.0; 2] },
                _ => ParamKind::Float {
                    default: 0.0,
                    min: -10.0,
                    max: 10.0,
                    unit: "",
                },
            };
            let back = parse(&kind, &to_text(&v)).unwrap();
            let norm = |v: ParamValue| match v {
                ParamValue::Float(0.0) => ParamValue::Float(0.0),
                v => v,
            };
            assert_eq!(norm(back), norm(v));
        }
        assert_eq!(float_text(3.0), "3.0");
        assert_eq!(string_text("a\"b\\"), r#""a\"b\\""#);
    }

    proptest::proptest! {
        /// Any text given to `--set` for any parameter of any node kind: an
        /// accepted value passes its kind's check and its canonical text reads
        /// back to the same value; a refused one is one line. Never a panic.
        #[test]
        fn any_cli_text_for_any_parameter_is_a_checked_value_or_one_line(
            text in proptest::prop_oneof![
                "-?[0-9]{1,4}(\\.[0-9]{1,3})?(e-?[0-9]{1,3})?",
                "\\(-?[0-9]{1,4}(\\.[0-9])?, ?-?[0-9]{1,4}(\\.[0-9])?(, ?-?[0-9](\\.[0-9]{1,2})?)?\\)",
                "\\[(\\(-?[0-9]{1,3}, -?[0-9]{1,3}\\),? ?){0,4}\\]",
                "\\{ ?(\"[a-z_]{1,8}\": ?(-?[0-9]{1,3}(\\.[0-9])?|\"[a-z_]{1,8}\"|true|\\([0-9]{1,3}, [0-9]{1,3}\\)),? ?){0,3}\\}",
                "[a-z_]{1,14}|true|false|NaN|inf|-inf|\"\"",
                "[-+0-9.eEaINnfi(),\\[\\]{}\":_# a-z]{0,24}",
            ],
            pick in 0usize..10_000,
        ) {
            let kinds: Vec<&ParamKind> = rilievo_nodes::ALL
                .iter()
                .flat_map(|n| n.params().iter().map(|p| &p.kind))
                .collect();
            let kind = kinds[pick % kinds.len()];
            match from_cli_text(kind, &text) {
                Ok(v) => {
                    proptest::prop_assert!(kind.check(&v).is_ok());
                    let back = from_cli_text(kind, &to_text(&v));
                    let same = |a: &ParamValue, b: &ParamValue| {
                        let (mut x, mut y) = (Vec::new(), Vec::new());
                        a.canonical_bytes(&mut x);
                        b.canonical_bytes(&mut y);
                        x == y
                    };
                    proptest::prop_assert!(
                        back.as_ref().is_ok_and(|b| same(b, &v)),
                        "{text:?} -> {v:?} -> {:?} -> {back:?}",
                        to_text(&v)
                    );
                }
                Err(e) => proptest::prop_assert!(!e.contains('\n'), "{e}"),
            }
        }
    }

    #[test]
    fn cli_accepts_bare_words_for_choices() {
        assert_eq!(
            from_cli_text(&CHOICE, "b"),
            Ok(ParamValue::Text("b".into()))
        );
        assert!(from_cli_text(&CHOICE, "z").unwrap_err().contains("one of"));
        assert!(
            from_cli_text(&FLOAT, "abc")
                .unwrap_err()
                .contains("expects a number")
        );
        assert!(
            from_cli_text(&FLOAT, "(1,")
                .unwrap_err()
                .contains("not valid RON")
        );
    }
}
