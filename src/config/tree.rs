//! From file text and environment to a typed [`Config`]: merge with the `config` crate, check
//! the merged tree against the known keys, deserialise, validate.
//!
//! The known keys and their types come from [`Config::schema`] serialised to JSON, so a key
//! added to a config struct is known here without a list to keep in sync.

use super::{
    env_keys, validate, Config, ConfigError, FileText, Origin, Problem, ProblemKind, ENV_PREFIX,
    ENV_SEPARATOR,
};
use crate::text::levenshtein;
use config::{Environment, File, FileFormat, Source, Value, ValueKind};
use serde_json::Value as Json;
use std::collections::{BTreeMap, HashMap};
use toml::de::{DeTable, DeValue};

/// What the `config` crate calls values that came from the environment.
const ENV_ORIGIN: &str = "the environment";

/// Keys that moved, and where to: an old file gets an error that names the new key.
const MOVED: [(&str, &str); 2] = [
    // One input range for the CAN decoder and the pipeline.
    ("can.max_gyro", "pipeline.limits.max_gyro"),
    ("can.max_acc", "pipeline.limits.max_acc"),
];

pub(super) fn build(
    file: Option<&FileText>,
    env: BTreeMap<String, String>,
) -> Result<Config, ConfigError> {
    let lines = file.map(key_lines).transpose()?;
    let mut builder = config::Config::builder();
    if let Some(f) = file {
        builder = builder.add_source(File::from_str(&f.text, FileFormat::Toml));
    }
    let env_keys = env_keys(&env);
    if !env.is_empty() {
        let prefix = ENV_PREFIX.trim_end_matches('_');
        builder = builder.add_source(
            Environment::with_prefix(prefix)
                .prefix_separator("_")
                .separator(ENV_SEPARATOR)
                .source(Some(env.into_iter().collect())),
        );
    }
    let merged = builder
        .build()
        .and_then(|c| c.collect())
        .map_err(|e| ConfigError::Other(e.to_string()))?;
    let schema =
        serde_json::to_value(Config::schema()).map_err(|e| ConfigError::Other(e.to_string()))?;
    let ctx = Ctx {
        file_name: file.map(|f| f.name.as_str()),
        lines: lines.unwrap_or_default(),
        env_keys,
        known: known_paths(&schema),
    };

    let mut problems = Vec::new();
    let empty = serde_json::Map::new();
    let user = ctx.table(
        &merged,
        schema.as_object().unwrap_or(&empty),
        "",
        &mut problems,
    );
    if !problems.is_empty() {
        return Err(ConfigError::Problems(problems));
    }
    let defaults = match toml::Value::try_from(Config::default()) {
        Ok(toml::Value::Table(t)) => t,
        Ok(_) => toml::Table::new(),
        Err(e) => return Err(ConfigError::Other(e.to_string())),
    };
    ctx.foreign_variant_keys(&defaults, &user, &mut problems);
    if !problems.is_empty() {
        return Err(ConfigError::Problems(problems));
    }
    let cfg = ctx.deserialize(&defaults, &user)?;
    let problems: Vec<Problem> = validate::check(&cfg)
        .into_iter()
        .map(|(key, msg)| Problem {
            origin: ctx.origin(&key),
            key,
            kind: ProblemKind::Invalid(msg),
        })
        .collect();
    if problems.is_empty() {
        Ok(cfg)
    } else {
        Err(ConfigError::Problems(problems))
    }
}

/// Tables that hold one of several variants (serde internally tagged enums), with the tag
/// key: a user table with another tag value replaces the default whole instead of merging
/// into it (`[can.time] source = "receive"` must not inherit the signal variant's keys).
const TAGGED: [(&str, &str); 1] = [("can.time", "source")];

/// `top` over `base`, key by key, tables merged recursively (see [`TAGGED`]): a user who
/// sets `can.gyro.z.sign` keeps the default message and signal names of that axis.
fn overlay(base: &toml::Table, top: &toml::Table, path: &str) -> toml::Table {
    let mut out = base.clone();
    for (k, tv) in top {
        let p = join(path, k);
        let merged = match (base.get(k), tv) {
            (Some(toml::Value::Table(bt)), toml::Value::Table(tt))
                if !switches_variant(&p, bt, tt) =>
            {
                toml::Value::Table(overlay(bt, tt, &p))
            }
            _ => tv.clone(),
        };
        out.insert(k.clone(), merged);
    }
    out
}

fn table_at<'t>(table: &'t toml::Table, path: &str) -> Option<&'t toml::Table> {
    path.split('.').try_fold(table, |t, k| t.get(k)?.as_table())
}

fn switches_variant(path: &str, base: &toml::Table, top: &toml::Table) -> bool {
    TAGGED
        .iter()
        .any(|(p, tag)| *p == path && top.get(*tag).is_some_and(|v| Some(v) != base.get(*tag)))
}

struct Ctx<'a> {
    file_name: Option<&'a str>,
    /// Dotted key → line in the file where it is written.
    lines: HashMap<String, usize>,
    /// Dotted key → environment variable that set it.
    env_keys: HashMap<String, String>,
    /// Every valid dotted key, for suggestions.
    known: Vec<String>,
}

impl Ctx<'_> {
    /// Keys of the default variant in a table that switched to another one (serde would
    /// ignore them silently: `message` is meaningless with `source = "receive"`).
    fn foreign_variant_keys(
        &self,
        defaults: &toml::Table,
        user: &toml::Table,
        out: &mut Vec<Problem>,
    ) {
        for (path, tag) in TAGGED {
            let (Some(base), Some(top)) = (table_at(defaults, path), table_at(user, path)) else {
                continue;
            };
            if !switches_variant(path, base, top) {
                continue;
            }
            let default_tag = base.get(tag).map(|v| v.to_string()).unwrap_or_default();
            for k in top.keys().filter(|k| *k != tag && base.contains_key(*k)) {
                let key = join(path, k);
                out.push(Problem {
                    origin: self.origin(&key),
                    key,
                    kind: ProblemKind::Invalid(format!("only used with {tag} = {default_tag}")),
                });
            }
        }
    }

    /// Where `key` was set: the environment wins over the file (it is applied last), and a key
    /// the file does not spell out is blamed on its nearest written ancestor.
    fn origin(&self, key: &str) -> Origin {
        if let Some(var) = self.env_keys.get(key) {
            return Origin::Env { var: var.clone() };
        }
        let child = format!("{key}.");
        if let Some(var) = self
            .env_keys
            .iter()
            .filter(|(k, _)| k.starts_with(&child))
            .map(|(_, v)| v)
            .min()
        {
            return Origin::Env { var: var.clone() };
        }
        let mut k = key;
        loop {
            if let (Some(line), Some(path)) = (self.lines.get(k), self.file_name) {
                return Origin::File {
                    path: path.to_string(),
                    line: *line,
                };
            }
            match k.rfind(['.', '[']) {
                Some(i) => k = &k[..i],
                None => return Origin::Default,
            }
        }
    }

    fn table(
        &self,
        user: &HashMap<String, Value>,
        schema: &serde_json::Map<String, Json>,
        path: &str,
        out: &mut Vec<Problem>,
    ) -> toml::Table {
        let mut keys: Vec<&String> = user.keys().collect();
        keys.sort();
        let mut table = toml::Table::new();
        for k in keys {
            let Some(v) = user.get(k) else {
                continue;
            };
            let p = join(path, k);
            match schema.get(k.as_str()) {
                Some(s) => {
                    if let Some(tv) = self.value(v, s, &p, out) {
                        table.insert(k.clone(), tv);
                    }
                }
                None => self.unknown(v, &p, out),
            }
        }
        table
    }

    /// Every leaf under an unknown key is reported, with the nearest known key.
    fn unknown(&self, v: &Value, path: &str, out: &mut Vec<Problem>) {
        if let ValueKind::Table(t) = &v.kind {
            if !t.is_empty() {
                let mut keys: Vec<&String> = t.keys().collect();
                keys.sort();
                for k in keys {
                    if let Some(child) = t.get(k) {
                        self.unknown(child, &join(path, k), out);
                    }
                }
                return;
            }
        }
        let kind = match MOVED.iter().find(|(old, _)| *old == path) {
            Some((_, new)) => ProblemKind::Invalid(format!(
                "moved to '{new}' (one range for the CAN decoder and the pipeline)"
            )),
            None => ProblemKind::UnknownKey {
                suggestion: suggest(path, &self.known),
            },
        };
        out.push(Problem {
            key: path.to_string(),
            kind,
            origin: self.origin(path),
        });
    }

    /// The value as the schema's type, or a problem. Environment values are strings: parsed
    /// as the type the key has.
    fn value(
        &self,
        v: &Value,
        schema: &Json,
        path: &str,
        out: &mut Vec<Problem>,
    ) -> Option<toml::Value> {
        let from_env = v.origin() == Some(ENV_ORIGIN);
        let env_str = match &v.kind {
            ValueKind::String(s) if from_env => Some(s.trim()),
            _ => None,
        };
        let (expected, got): (&'static str, Option<toml::Value>) = match schema {
            Json::Object(s) => match &v.kind {
                ValueKind::Table(t) => {
                    return Some(toml::Value::Table(self.table(t, s, path, out)));
                }
                _ => ("a table of keys", None),
            },
            Json::Array(items) => match &v.kind {
                ValueKind::Array(a) => {
                    let item = items.first().unwrap_or(&Json::Null);
                    let converted = a
                        .iter()
                        .enumerate()
                        .filter_map(|(i, e)| self.value(e, item, &format!("{path}[{i}]"), out))
                        .collect();
                    return Some(toml::Value::Array(converted));
                }
                _ => ("an array", None),
            },
            // An optional key without a default: no type to check here, serde checks it.
            Json::Null => return raw(v),
            Json::Bool(_) => (
                "true or false",
                match (&v.kind, env_str) {
                    (ValueKind::Boolean(b), _) => Some(toml::Value::Boolean(*b)),
                    (_, Some(s)) if s.eq_ignore_ascii_case("true") => {
                        Some(toml::Value::Boolean(true))
                    }
                    (_, Some(s)) if s.eq_ignore_ascii_case("false") => {
                        Some(toml::Value::Boolean(false))
                    }
                    _ => None,
                },
            ),
            Json::Number(n) if n.is_f64() => (
                "a number",
                match (&v.kind, env_str) {
                    (ValueKind::Float(x), _) => Some(toml::Value::Float(*x)),
                    (ValueKind::I64(i), _) => Some(toml::Value::Float(*i as f64)),
                    (ValueKind::U64(i), _) => Some(toml::Value::Float(*i as f64)),
                    (_, Some(s)) => s.parse::<f64>().ok().map(toml::Value::Float),
                    _ => None,
                },
            ),
            Json::Number(_) => (
                "an integer",
                match (&v.kind, env_str) {
                    (ValueKind::I64(i), _) => Some(toml::Value::Integer(*i)),
                    (ValueKind::U64(i), _) => i64::try_from(*i).ok().map(toml::Value::Integer),
                    (_, Some(s)) => s.parse::<i64>().ok().map(toml::Value::Integer),
                    _ => None,
                },
            ),
            Json::String(_) => (
                "a string",
                match &v.kind {
                    ValueKind::String(s) => Some(toml::Value::String(s.clone())),
                    _ => None,
                },
            ),
        };
        if got.is_none() {
            out.push(Problem {
                key: path.to_string(),
                kind: ProblemKind::WrongType {
                    expected,
                    found: describe(v),
                },
                origin: self.origin(path),
            });
        }
        got
    }

    /// Serde's own checks (integer ranges, enum names) come without a key: on an error, each
    /// user value (then each user table, deepest first) is deserialised alone over the
    /// defaults to find the one it comes from.
    fn deserialize(
        &self,
        defaults: &toml::Table,
        user: &toml::Table,
    ) -> Result<Config, ConfigError> {
        let err = match Config::deserialize_table(overlay(defaults, user, "")) {
            Ok(cfg) => return Ok(cfg),
            Err(e) => e,
        };
        let mut units = Vec::new();
        units_of(user, "", 0, &mut units);
        units.sort_by_key(|(_, depth, _)| std::cmp::Reverse(*depth));
        for (key, _, alone) in units {
            if Config::deserialize_table(overlay(defaults, &alone, ""))
                .err()
                .as_ref()
                == Some(&err)
            {
                let message = err
                    .strip_prefix(&format!("{key}: "))
                    .unwrap_or(&err)
                    .to_string();
                return Err(ConfigError::Problems(vec![Problem {
                    origin: self.origin(&key),
                    key,
                    kind: ProblemKind::Invalid(message),
                }]));
            }
        }
        Err(ConfigError::Other(err))
    }
}

impl Config {
    fn deserialize_table(table: toml::Table) -> Result<Self, String> {
        toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| e.message().trim().to_string())
    }
}

/// Every value and table under `table` with its dotted path and depth, each inside a table
/// holding only it.
fn units_of(
    table: &toml::Table,
    path: &str,
    depth: usize,
    out: &mut Vec<(String, usize, toml::Table)>,
) {
    for (k, v) in table {
        let p = join(path, k);
        if let toml::Value::Table(t) = v {
            let mut inner = Vec::new();
            units_of(t, &p, depth + 1, &mut inner);
            for (ip, d, it) in inner {
                let mut wrapped = toml::Table::new();
                wrapped.insert(k.clone(), toml::Value::Table(it));
                out.push((ip, d, wrapped));
            }
        }
        let mut alone = toml::Table::new();
        alone.insert(k.clone(), v.clone());
        out.push((p, depth, alone));
    }
}

fn raw(v: &Value) -> Option<toml::Value> {
    Some(match &v.kind {
        ValueKind::Nil => return None,
        ValueKind::Boolean(b) => toml::Value::Boolean(*b),
        ValueKind::I64(i) => toml::Value::Integer(*i),
        ValueKind::I128(i) => toml::Value::Integer(i64::try_from(*i).ok()?),
        ValueKind::U64(i) => toml::Value::Integer(i64::try_from(*i).ok()?),
        ValueKind::U128(i) => toml::Value::Integer(i64::try_from(*i).ok()?),
        ValueKind::Float(x) => toml::Value::Float(*x),
        ValueKind::String(s) => toml::Value::String(s.clone()),
        ValueKind::Table(t) => toml::Value::Table(
            t.iter()
                .filter_map(|(k, v)| Some((k.clone(), raw(v)?)))
                .collect(),
        ),
        ValueKind::Array(a) => toml::Value::Array(a.iter().filter_map(raw).collect()),
    })
}

fn describe(v: &Value) -> String {
    match &v.kind {
        ValueKind::Nil => "nothing".into(),
        ValueKind::Boolean(b) => format!("boolean {b}"),
        ValueKind::I64(i) => format!("integer {i}"),
        ValueKind::I128(i) => format!("integer {i}"),
        ValueKind::U64(i) => format!("integer {i}"),
        ValueKind::U128(i) => format!("integer {i}"),
        ValueKind::Float(x) => format!("number {x}"),
        ValueKind::String(s) => format!("string {s:?}"),
        ValueKind::Table(_) => "a table".into(),
        ValueKind::Array(_) => "an array".into(),
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Every dotted path of the schema, tables included (not inside arrays).
fn known_paths(schema: &Json) -> Vec<String> {
    fn walk(v: &Json, path: &str, out: &mut Vec<String>) {
        if let Json::Object(m) = v {
            for (k, child) in m {
                let p = join(path, k);
                walk(child, &p, out);
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(schema, "", &mut out);
    out.sort();
    out
}

/// Every leaf key of the schema, sorted.
pub(super) fn leaf_keys() -> Vec<String> {
    fn walk(v: &Json, path: &str, out: &mut Vec<String>) {
        match v {
            Json::Object(m) => m.iter().for_each(|(k, c)| walk(c, &join(path, k), out)),
            _ => out.push(path.to_string()),
        }
    }
    let mut out = Vec::new();
    if let Ok(schema) = serde_json::to_value(Config::schema()) {
        walk(&schema, "", &mut out);
    }
    out.sort();
    out
}

/// Dotted key → line of the file where the key is written, or the syntax error.
fn key_lines(file: &FileText) -> Result<HashMap<String, usize>, ConfigError> {
    let line_of = |offset: usize| {
        file.text[..offset.min(file.text.len())]
            .matches('\n')
            .count()
            + 1
    };
    let doc = DeTable::parse(&file.text).map_err(|e| {
        let start = e.span().map(|s| s.start).unwrap_or(0);
        let start = (0..=start.min(file.text.len()))
            .rev()
            .find(|&i| file.text.is_char_boundary(i))
            .unwrap_or(0);
        let line_start = file.text[..start].rfind('\n').map(|i| i + 1).unwrap_or(0);
        ConfigError::Syntax {
            path: file.name.clone(),
            line: line_of(start),
            column: file.text[line_start..start].chars().count() + 1,
            message: e.message().trim().to_string(),
        }
    })?;
    fn walk(
        t: &DeTable<'_>,
        path: &str,
        line_of: &dyn Fn(usize) -> usize,
        out: &mut HashMap<String, usize>,
    ) {
        for (k, v) in t.iter() {
            let p = join(path, k.get_ref());
            let span = k.span();
            if span.end > span.start {
                out.entry(p.clone()).or_insert_with(|| line_of(span.start));
            }
            match v.get_ref() {
                DeValue::Table(inner) => walk(inner, &p, line_of, out),
                DeValue::Array(items) => {
                    for (i, item) in items.iter().enumerate() {
                        let ip = format!("{p}[{i}]");
                        out.entry(ip.clone())
                            .or_insert_with(|| line_of(item.span().start));
                        if let DeValue::Table(inner) = item.get_ref() {
                            walk(inner, &ip, line_of, out);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    let mut out = HashMap::new();
    walk(doc.get_ref(), "", &line_of, &mut out);
    Ok(out)
}

/// The nearest of `known` to `unknown` by edit distance (case-insensitive), if it is close
/// enough to be a typo: at most 2 edits, or a third of the key's length. Failing that, the one
/// value key with the same last segment (a key put in the wrong section).
pub(crate) fn suggest(unknown: &str, known: &[String]) -> Option<String> {
    let u = unknown.to_ascii_lowercase();
    let limit = (u.chars().count() / 3).max(2);
    // Ties go to a key the unknown one abbreviates ('input_iface' → 'input_interface').
    let best = known
        .iter()
        .map(|k| {
            let kl = k.to_ascii_lowercase();
            (levenshtein(&u, &kl), !is_subsequence(&u, &kl), k)
        })
        .min_by_key(|(d, abbrev, _)| (*d, *abbrev));
    if let Some((d, _, k)) = best {
        if d <= limit {
            return Some(k.clone());
        }
    }
    let leaf = |s: &str| s.rsplit('.').next().unwrap_or(s).to_ascii_lowercase();
    let is_table = |k: &str| {
        known
            .iter()
            .any(|o| o.len() > k.len() && o.starts_with(k) && o[k.len()..].starts_with('.'))
    };
    let same: Vec<&String> = known
        .iter()
        .filter(|k| leaf(k) == leaf(&u) && !is_table(k))
        .collect();
    match same.as_slice() {
        [one] => Some((*one).clone()),
        _ => None,
    }
}

/// Whether the characters of `a` appear in `b` in order.
fn is_subsequence(a: &str, b: &str) -> bool {
    let mut rest = b.chars();
    a.chars().all(|c| rest.any(|d| d == c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_typos_and_moved_keys_but_not_noise() {
        let known: Vec<String> = [
            "detector.model",
            "daemon.input_interface",
            "logging.filter",
            "pipeline.filter",
            "pipeline.filter.process",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        assert_eq!(
            suggest("detecter.model", &known).as_deref(),
            Some("detector.model")
        );
        assert_eq!(
            suggest("daemon_input_interface", &known).as_deref(),
            Some("daemon.input_interface")
        );
        assert_eq!(
            suggest("Daemon.Input_Interface", &known).as_deref(),
            Some("daemon.input_interface")
        );
        assert_eq!(
            suggest("daemon.filter", &known).as_deref(),
            Some("logging.filter")
        );
        assert_eq!(suggest("colour", &known), None);
        let close: Vec<String> = ["daemon.input_dbc", "daemon.input_interface"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(
            suggest("daemon.input_iface", &close).as_deref(),
            Some("daemon.input_interface")
        );
    }
}
