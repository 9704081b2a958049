//! `rodshape run --config FILE`: `run`'s options from a TOML file, and `run
//! --print-config`: the effective options written as such a file.
//!
//! Every option of `run` is a key of the file, named as its flag (`--budget-us`:
//! `budget_us`), in one of the groups of [`KEYS`]. The file becomes `run`'s own arguments,
//! put before the command line's, and clap parses them all with the one definition of
//! `run` (a later option overrides an earlier one there): the same parsers, ranges,
//! defaults and relations for the file as for the flags, and after that the same checks
//! (`run`'s, and the daemon configuration's own `validate`). Nothing here knows what a
//! value means, only its TOML type.

use std::ffi::OsString;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::ArgMatches;
use clap::parser::ValueSource;

/// The TOML type of a key, and what becomes of it on the command line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Kind {
    /// `true` or `false`: the switch given or not.
    Flag,
    /// A whole number.
    Integer,
    /// A number (a whole one too).
    Number,
    /// An array of numbers, `a,b,c` on the command line.
    Numbers,
    /// A string.
    Text,
    /// A file's path, relative to the configuration file.
    Path,
    /// `--sensor`: a string, its `sim:SCENE` file relative to the configuration file.
    Sensor,
}

impl Kind {
    fn expected(self) -> &'static str {
        match self {
            Kind::Flag => "true or false",
            Kind::Integer => "a whole number",
            Kind::Number => "a number",
            Kind::Numbers => "an array of numbers",
            Kind::Text => "a string",
            Kind::Path => "a string, a file's path (relative to this file)",
            Kind::Sensor => "a string, a sensor as --sensor takes it",
        }
    }
}

/// Every option of `run` as (group, key, kind), in the order `--print-config` writes
/// them; the key is the option's clap id, its flag with `_` for `-`.
pub(crate) const KEYS: [(&str, &str, Kind); 51] = [
    ("sensor", "sensor", Kind::Sensor),
    ("sensor", "sinc", Kind::Integer),
    ("sensor", "wait_for_sensor", Kind::Number),
    ("rod", "rod", Kind::Path),
    ("rod", "calib", Kind::Path),
    ("rod", "radius", Kind::Number),
    ("rod", "internal", Kind::Flag),
    ("rod", "dynamics", Kind::Flag),
    ("rod", "max_dynamic_error", Kind::Number),
    ("budget", "budget_us", Kind::Number),
    ("budget", "tip_error", Kind::Number),
    ("budget", "error_estimate", Kind::Flag),
    ("budget", "scheme", Kind::Text),
    ("budget", "segments", Kind::Integer),
    ("budget", "realtime", Kind::Flag),
    ("budget", "cpu", Kind::Integer),
    ("budget", "busy_poll", Kind::Flag),
    ("outputs", "format", Kind::Text),
    ("outputs", "publish", Kind::Text),
    ("outputs", "publish_hz", Kind::Number),
    ("outputs", "record", Kind::Path),
    ("outputs", "record_shapes", Kind::Text),
    ("outputs", "overwrite", Kind::Flag),
    ("outputs", "stop_on_record_error", Kind::Flag),
    ("outputs", "duration", Kind::Number),
    ("outputs", "stats_every", Kind::Number),
    ("viewer", "viewer", Kind::Text),
    ("viewer", "viewer_token", Kind::Text),
    ("ros2", "ros2", Kind::Flag),
    ("ros2", "ros2_namespace", Kind::Text),
    ("ros2", "ros2_hz", Kind::Number),
    ("ros2", "ros2_interface", Kind::Text),
    ("foxglove", "foxglove", Kind::Text),
    ("foxglove", "foxglove_hz", Kind::Number),
    ("foxglove", "foxglove_allow_origin", Kind::Text),
    ("base_pose", "base_orientation", Kind::Numbers),
    ("base_pose", "base_pose", Kind::Text),
    ("base_pose", "max_pose_age_ms", Kind::Number),
    ("base_pose", "base_frame", Kind::Text),
    ("base_pose", "world_frame", Kind::Text),
    ("base_pose", "base_imu", Kind::Text),
    ("base_pose", "imu_frame", Kind::Text),
    ("base_pose", "imu_rotation", Kind::Numbers),
    ("actuation", "actuation", Kind::Text),
    ("actuation", "max_actuation_age_ms", Kind::Number),
    ("actuation", "actuation_clock", Kind::Text),
    ("uncertainty", "uncertainty", Kind::Flag),
    ("uncertainty", "uncertainty_method", Kind::Text),
    ("uncertainty", "wrench_sigma", Kind::Numbers),
    ("uncertainty", "actuation_sigma", Kind::Numbers),
    ("uncertainty", "max_tip_sigma", Kind::Number),
];

/// The groups, in order.
fn groups() -> Vec<&'static str> {
    let mut groups: Vec<&str> = Vec::new();
    for (g, _, _) in KEYS {
        if !groups.contains(&g) {
            groups.push(g);
        }
    }
    groups
}

/// The flag of a key: `budget_us` is `--budget-us`.
pub(crate) fn flag(key: &str) -> String {
    format!("--{}", key.replace('_', "-"))
}

/// Largest configuration file read, bytes.
const MAX_FILE: u64 = rodshape::files::MAX_SMALL_FILE;

/// A configuration file, read: `run`'s arguments from it, and where each key was.
#[derive(Debug)]
pub(crate) struct ConfigFile {
    /// The file, as given.
    pub path: PathBuf,
    /// `--flag=value` (or `--flag`) per key set, in the file's order.
    pub args: Vec<OsString>,
    /// Per key set: (group, key, line).
    pub keys: Vec<(&'static str, &'static str, usize)>,
}

impl ConfigFile {
    /// Reads `path`: every key known and of its type, else an error naming the key and
    /// its line.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = rodshape::files::read_to_string_bounded(path, MAX_FILE)
            .with_context(|| format!("cannot read config {}", path.display()))?;
        Self::parse(path, &text)
    }

    /// Reads `text`, the file `path`'s.
    pub fn parse(path: &Path, text: &str) -> anyhow::Result<Self> {
        let at = |line: usize| format!("config {} line {line}", path.display());
        let table: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        let spans = toml::de::DeTable::parse(text).map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        let line_of = |group: &str, key: Option<&str>| line_of(text, spans.get_ref(), group, key);
        let dir = path.parent().unwrap_or(Path::new(""));
        let mut file = Self {
            path: path.to_owned(),
            args: Vec::new(),
            keys: Vec::new(),
        };
        for (group, value) in &table {
            let toml::Value::Table(entries) = value else {
                let hint = match KEYS.iter().find(|(_, k, _)| k == group) {
                    Some((g, k, _)) => format!("`{k}` goes in its group: [{g}] {k} = ..."),
                    None => format!("the groups: {}", groups().join(", ")),
                };
                bail!("{}: `{group}` is not a group ({hint})", at(line_of(group, None)));
            };
            if !groups().contains(&group.as_str()) {
                bail!(
                    "{}: unknown group [{group}] (the groups: {})",
                    at(line_of(group, None)),
                    groups().join(", ")
                );
            }
            for (key, value) in entries {
                let line = line_of(group, Some(key));
                let Some(&(g, k, kind)) = KEYS.iter().find(|(g, k, _)| g == group && k == key) else {
                    let hint = match KEYS.iter().find(|(_, k, _)| k == key) {
                        Some((g, _, _)) => format!("`{key}` is a key of [{g}]"),
                        None => format!(
                            "the keys of [{group}]: {}",
                            KEYS.iter()
                                .filter(|(g, _, _)| g == group)
                                .map(|(_, k, _)| *k)
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    };
                    bail!("{}: unknown key `{key}` in [{group}] ({hint})", at(line));
                };
                let arg = argument(k, kind, value, dir)
                    .with_context(|| format!("{}: [{g}] {k} = {value}: expected {}", at(line), kind.expected()))?;
                file.args.extend(arg);
                file.keys.push((g, k, line));
            }
        }
        Ok(file)
    }

    /// The lines of this file's keys whose flag `message` names (`--budget-us` not followed
    /// by more of a flag's name), but that the command line did not override (`given`):
    /// where an error about such a flag's value comes from.
    pub fn origins(&self, message: &str, given: &dyn Fn(&str) -> bool) -> Vec<String> {
        self.keys
            .iter()
            .filter(|(_, key, _)| !given(key) && names_flag(message, &flag(key)))
            .map(|(group, key, line)| format!("[{group}] {key} is set in config {} line {line}", self.path.display()))
            .collect()
    }

    /// The line of the key set for the argument clap names in `arg` (`--sinc <SINC>`), unless
    /// the command line overrode it (`given`).
    pub fn origin_of_arg(&self, arg: &str, given: &dyn Fn(&str) -> bool) -> Option<String> {
        let long = arg.split(['=', ' ']).next()?;
        self.keys
            .iter()
            .find(|(_, key, _)| flag(key) == long && !given(key))
            .map(|(group, key, line)| format!("config {} line {line}: [{group}] {key}", self.path.display()))
    }
}

/// Whether `message` holds `flag` as a whole flag (not the start of a longer one).
fn names_flag(message: &str, flag: &str) -> bool {
    message.match_indices(flag).any(|(i, _)| {
        message[i + flag.len()..]
            .chars()
            .next()
            .is_none_or(|c| !(c.is_ascii_alphanumeric() || c == '-'))
    })
}

/// The 1-based line of `[group]` (`key` `None`) or of `key` in it.
fn line_of(text: &str, table: &toml::de::DeTable<'_>, group: &str, key: Option<&str>) -> usize {
    fn find<'t, 'i>(table: &'t toml::de::DeTable<'i>, name: &str) -> Option<(usize, &'t toml::de::DeValue<'i>)> {
        table
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == name)
            .map(|(k, v)| (k.span().start, v.get_ref()))
    }
    let offset = find(table, group).and_then(|(at, value)| match (key, value) {
        (Some(key), toml::de::DeValue::Table(t)) => find(t, key).map(|(at, _)| at),
        _ => Some(at),
    });
    offset.map_or(0, |at| text[..at.min(text.len())].matches('\n').count() + 1)
}

/// The command-line argument for `key` of `kind` with `value` (none for a `false` switch);
/// `None` when the value is not of the kind.
fn argument(key: &str, kind: Kind, value: &toml::Value, dir: &Path) -> Option<Option<OsString>> {
    use toml::Value as V;
    let flag = flag(key);
    let with = |text: &dyn AsRef<std::ffi::OsStr>| {
        let mut arg = OsString::from(format!("{flag}="));
        arg.push(text);
        Some(Some(arg))
    };
    match (kind, value) {
        (Kind::Flag, V::Boolean(true)) => Some(Some(flag.into())),
        (Kind::Flag, V::Boolean(false)) => Some(None),
        (Kind::Integer, V::Integer(i)) => with(&i.to_string()),
        (Kind::Number, V::Integer(i)) => with(&i.to_string()),
        (Kind::Number, V::Float(f)) => with(&f.to_string()),
        (Kind::Numbers, V::Array(items)) => {
            let numbers: Option<Vec<String>> = items
                .iter()
                .map(|v| match v {
                    V::Integer(i) => Some(i.to_string()),
                    V::Float(f) => Some(f.to_string()),
                    _ => None,
                })
                .collect();
            with(&numbers?.join(","))
        }
        (Kind::Text, V::String(s)) => with(s),
        (Kind::Path, V::String(s)) => with(&dir.join(s)),
        (Kind::Sensor, V::String(s)) => match s.strip_prefix("sim:") {
            Some(scene) => {
                let mut spec = OsString::from("sim:");
                spec.push(dir.join(scene));
                with(&spec)
            }
            None => with(s),
        },
        _ => None,
    }
}

/// `run`'s arguments with `file`'s put first, right after `run` in `argv`.
pub(crate) fn with_file_args(argv: &[OsString], file: &ConfigFile) -> Vec<OsString> {
    let at = argv
        .iter()
        .skip(1)
        .position(|a| a == "run")
        .map_or(argv.len(), |i| i + 2);
    let mut all = argv[..at].to_vec();
    all.extend(file.args.iter().cloned());
    all.extend(argv[at..].iter().cloned());
    all
}

/// The effective configuration of `run` (`matches`: the file's options and the command
/// line's) as a file `--config` reads back to the same run: every key, those not set as
/// comments (with their default, where there is one). Paths are made absolute.
pub(crate) fn print(matches: &ArgMatches) -> anyhow::Result<String> {
    let mut out = String::from(
        "# rodshape run --config FILE: printed by `rodshape run --print-config`.\n\
         # Every option of `run` is a key of its group, named as its flag; a line in a\n\
         # comment is an option not set (with its default, where it has one).\n",
    );
    for group in groups() {
        let _ = write!(out, "\n[{group}]\n");
        for (_, key, kind) in KEYS.iter().filter(|(g, _, _)| *g == group) {
            let set = matches.value_source(key) == Some(ValueSource::CommandLine);
            let value = match matches.get_raw(key).and_then(|mut v| v.next()) {
                Some(raw) if *kind != Kind::Flag => Some(toml_value(key, *kind, raw)?),
                _ if *kind == Kind::Flag => Some(toml::Value::Boolean(set)),
                _ => None,
            };
            let _ = match (set, value) {
                (true, Some(v)) => writeln!(out, "{key} = {v}"),
                (false, Some(v)) => writeln!(out, "# {key} = {v}"),
                (_, None) => writeln!(out, "# {key} is not set"),
            };
        }
    }
    Ok(out)
}

/// The TOML value of `key`'s raw command-line text.
fn toml_value(key: &str, kind: Kind, raw: &std::ffi::OsStr) -> anyhow::Result<toml::Value> {
    use toml::Value as V;
    let absolute = |p: &Path| std::path::absolute(p).map(|p| p.to_string_lossy().into_owned());
    let text = raw
        .to_str()
        .with_context(|| format!("{} {raw:?}: not UTF-8, which TOML cannot hold", flag(key)))?;
    let number = |t: &str| {
        t.trim()
            .parse::<f64>()
            .with_context(|| format!("{} {text:?}: {t:?} is not a number", flag(key)))
    };
    Ok(match kind {
        Kind::Flag => unreachable!("a switch has no value"),
        Kind::Integer => V::Integer(
            text.parse()
                .with_context(|| format!("{} {text:?}: not a whole number", flag(key)))?,
        ),
        Kind::Number => V::Float(number(text)?),
        Kind::Numbers => V::Array(
            text.split(',')
                .map(|t| number(t).map(V::Float))
                .collect::<Result<_, _>>()?,
        ),
        Kind::Text => V::String(text.to_owned()),
        Kind::Path => V::String(absolute(Path::new(text))?),
        Kind::Sensor => V::String(match text.strip_prefix("sim:") {
            Some(scene) => format!("sim:{}", absolute(Path::new(scene))?),
            None => text.to_owned(),
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// The `run` command's options other than `--config`, `--print-config` and `--help`.
    fn run_options() -> Vec<(String, bool)> {
        let cli = crate::cli::Cli::command();
        let run = cli.find_subcommand("run").unwrap();
        run.get_arguments()
            .filter(|a| !["config", "print_config", "help"].contains(&a.get_id().as_str()))
            .map(|a| (a.get_id().to_string(), !a.get_action().takes_values()))
            .collect()
    }

    #[test]
    fn every_option_of_run_is_one_key_of_its_kind_named_as_its_flag() {
        let options = run_options();
        for (id, switch) in &options {
            let keys: Vec<_> = KEYS.iter().filter(|(_, k, _)| k == id).collect();
            assert_eq!(keys.len(), 1, "--{id}: {} keys", keys.len());
            assert_eq!(
                keys[0].2 == Kind::Flag,
                *switch,
                "{id}: a switch is a Flag key and only a switch"
            );
            let cli = crate::cli::Cli::command();
            let arg = cli
                .find_subcommand("run")
                .unwrap()
                .get_arguments()
                .find(|a| a.get_id() == id)
                .unwrap()
                .get_long()
                .unwrap()
                .to_owned();
            assert_eq!(format!("--{arg}"), flag(id));
        }
        assert_eq!(options.len(), KEYS.len(), "a key for an option run does not have");
    }

    #[test]
    fn a_flag_is_named_whole_in_a_message() {
        assert!(names_flag("--budget-us -1: must be", "--budget-us"));
        assert!(!names_flag("--base-pose-x", "--base-pose"));
        assert!(names_flag("needs --base-pose", "--base-pose"));
    }

    #[test]
    fn a_line_is_found_for_a_group_and_a_key() {
        let text = "# c\n[sensor]\nsinc = 64\n\n[outputs]\nduration = 1\n";
        let t = toml::de::DeTable::parse(text).unwrap();
        assert_eq!(line_of(text, t.get_ref(), "sensor", None), 2);
        assert_eq!(line_of(text, t.get_ref(), "sensor", Some("sinc")), 3);
        assert_eq!(line_of(text, t.get_ref(), "outputs", Some("duration")), 6);
    }
}
