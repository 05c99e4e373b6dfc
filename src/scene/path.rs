//! Field paths into a scene file, spelled as the validation errors spell them
//! (`screens[0].shape.wall_width`, `leds[1].layout.count`, `material.r_min`,
//! `projectors[0].position[2]`): how a study names what it varies.
//!
//! A path walks the scene as its serde data: struct fields by name, list and tuple items by
//! index. An enum's variant is stepped through without being named (`shape.wall_width`,
//! not `shape.Corner.wall_width`), as the file reads. Setting a value checks its shape
//! against what is there: a whole number for a count, a number for every component when a
//! vector is given one number (`material.r_min = 0.4` is grey), and the scene must still
//! parse; whether the value makes sense is [`SceneFile::build`]'s to say.

use serde_json::Value;
use std::fmt;
use std::str::FromStr;

use super::SceneFile;

/// A parsed field path.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct FieldPath {
    text: String,
    steps: Vec<Step>,
}

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Step {
    Field(String),
    Index(usize),
}

/// Why a field path cannot be used on a scene.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct PathError {
    /// The path as written.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl PathError {
    fn new(path: &str, message: impl Into<String>) -> Self {
        Self {
            path: path.to_string(),
            message: message.into(),
        }
    }
}

impl FromStr for FieldPath {
    type Err = PathError;

    fn from_str(text: &str) -> Result<Self, PathError> {
        let fail = |message: &str| PathError::new(text, message);
        let mut steps = Vec::new();
        for part in text.split('.') {
            let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
            if name.is_empty() {
                return Err(fail("every step needs a field name (e.g. `leds[0].depth`)"));
            }
            if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                return Err(fail(&format!(
                    "`{name}` is not a field name (letters, digits and `_`)"
                )));
            }
            steps.push(Step::Field(name.to_string()));
            while !rest.is_empty() {
                let close = rest
                    .find(']')
                    .filter(|_| rest.starts_with('['))
                    .ok_or_else(|| fail("an index is written `[N]`"))?;
                let index = rest[1..close]
                    .parse()
                    .map_err(|_| fail(&format!("`{}` is not an index", &rest[1..close])))?;
                steps.push(Step::Index(index));
                rest = &rest[close + 1..];
            }
        }
        Ok(Self {
            text: text.to_string(),
            steps,
        })
    }
}

impl FieldPath {
    /// Whether setting this field sets `other` too: they are one field, or `other` lies
    /// inside this one (`material.r_min` holds `material.r_min[0]`).
    pub fn holds(&self, other: &FieldPath) -> bool {
        other.steps.starts_with(&self.steps)
    }

    /// Whether the two name one field or one holds the other: given one value together,
    /// they set a part of the scene twice.
    pub fn overlaps(&self, other: &FieldPath) -> bool {
        self.holds(other) || other.holds(self)
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl serde::Serialize for FieldPath {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.text)
    }
}

impl SceneFile {
    /// The scene as serde data, the form paths walk.
    fn as_data(&self) -> Value {
        serde_json::to_value(self).expect("a scene is plain data")
    }

    /// The value at `path`.
    pub fn field(&self, path: &FieldPath) -> Result<Value, PathError> {
        let mut data = self.as_data();
        Ok(slot(&mut data, path, false)?.clone())
    }

    /// Checks that `path` names a field a study can set: one the scene has, or an optional
    /// one it leaves out (`projectors[0].lumens` where the scene gives `power`; the
    /// scene's own check then says whether the value fits with the rest).
    pub fn settable(&self, path: &FieldPath) -> Result<(), PathError> {
        let missing = match self.field(path) {
            Ok(_) => return Ok(()),
            Err(error) => error,
        };
        // A field the scene leaves out and takes as empty or as a number (an optional
        // number is written bare, `lumens: 6000`).
        for probe in [Value::Null, Value::from(1.0)] {
            let mut data = self.as_data();
            if let Ok(place) = slot(&mut data, path, true) {
                *place = probe;
                if serde_json::from_value::<SceneFile>(data).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(missing)
    }

    /// The scene with each path set to its value, in order.
    pub fn with_fields<'a>(
        &self,
        assignments: impl IntoIterator<Item = (&'a FieldPath, &'a Value)>,
    ) -> Result<SceneFile, PathError> {
        let mut data = self.as_data();
        let mut last = None;
        let mut set: Vec<&FieldPath> = Vec::new();
        for (path, value) in assignments {
            let place = slot(&mut data, path, true)?;
            let value = match (value, path.steps.last()) {
                (Value::String(text), Some(Step::Field(field))) if place.is_object() => {
                    variant_value(field, text).map_err(|m| PathError::new(&path.text, m))?
                }
                _ => value.clone(),
            };
            *place = shaped_like(place, &value)
                .map_err(|message| PathError::new(&path.text, message))?;
            drop_alternative(&mut data, path, &set)?;
            set.push(path);
            last = Some(path.text.clone());
        }
        serde_json::from_value(data).map_err(|e| {
            PathError::new(
                last.as_deref().unwrap_or("<scene>"),
                format!("the scene does not take this value: {e}"),
            )
        })
    }
}

/// Fields of which a projector gives one or the other: its brightness and its lens.
const ALTERNATIVES: [(&str, &str); 2] = [("power", "lumens"), ("fov_y_deg", "throw_ratio")];

/// Removes, from a projector, the alternative of the field `path` has just set (a study
/// that sets `projectors[0].lumens` on a scene giving `power` means the lumens instead);
/// refused when the same assignments (`set`) gave the alternative too.
fn drop_alternative(
    data: &mut Value,
    path: &FieldPath,
    set: &[&FieldPath],
) -> Result<(), PathError> {
    let [Step::Field(list), Step::Index(_), Step::Field(name)] = path.steps.as_slice() else {
        return Ok(());
    };
    let Some(other) = ALTERNATIVES
        .iter()
        .find_map(|&(a, b)| (name == a).then_some(b).or((name == b).then_some(a)))
    else {
        return Ok(());
    };
    if list != "projectors" {
        return Ok(());
    }
    let parent = &path.steps[..2];
    if let Some(both) = set.iter().find(|p| {
        p.steps.len() == 3 && p.steps[..2] == *parent && p.steps[2] == Step::Field(other.into())
    }) {
        return Err(PathError::new(
            &path.text,
            format!(
                "is set with `{}`: a projector takes one or the other",
                both.text
            ),
        ));
    }
    let parent = FieldPath {
        text: path.text.clone(),
        steps: parent.to_vec(),
    };
    if let Value::Object(fields) = slot(data, &parent, false)? {
        fields.remove(other);
    }
    Ok(())
}

/// The value `path` names in `data`. With `create`, a last field that the scene leaves out
/// (an optional one, such as `throw_ratio`) is added, for the scene's parser to accept or
/// refuse.
fn slot<'a>(
    data: &'a mut Value,
    path: &FieldPath,
    create: bool,
) -> Result<&'a mut Value, PathError> {
    let mut here = data;
    let mut walked = String::new();
    for (i, step) in path.steps.iter().enumerate() {
        here = step_into_variant(here, step);
        let last = i + 1 == path.steps.len();
        here = match step {
            Step::Field(name) => {
                let Value::Object(fields) = here else {
                    return Err(PathError::new(
                        &path.text,
                        format!("`{walked}` has no fields (it is {})", describe(here)),
                    ));
                };
                if !fields.contains_key(name) {
                    if !(create && last) {
                        let known: Vec<&str> = fields.keys().map(String::as_str).collect();
                        return Err(PathError::new(
                            &path.text,
                            format!(
                                "the scene has no field `{name}`{}; there: {}",
                                if walked.is_empty() {
                                    String::new()
                                } else {
                                    format!(" in `{walked}`")
                                },
                                known.join(", ")
                            ),
                        ));
                    }
                    fields.insert(name.clone(), Value::Null);
                }
                fields.get_mut(name).expect("present")
            }
            Step::Index(index) => {
                let Value::Array(items) = here else {
                    return Err(PathError::new(
                        &path.text,
                        format!("`{walked}` is not a list (it is {})", describe(here)),
                    ));
                };
                let len = items.len();
                items.get_mut(*index).ok_or_else(|| {
                    PathError::new(
                        &path.text,
                        format!("`{walked}` has {len} item(s); index {index} is past its end"),
                    )
                })?
            }
        };
        match step {
            Step::Field(name) if walked.is_empty() => walked.push_str(name),
            Step::Field(name) => {
                walked.push('.');
                walked.push_str(name);
            }
            Step::Index(index) => walked.push_str(&format!("[{index}]")),
        }
    }
    Ok(here)
}

/// An enum variant with data is `{ "Variant": data }` in serde's form; a field step walks
/// through it, since the scene file names the variant's fields directly.
fn step_into_variant<'a>(here: &'a mut Value, step: &Step) -> &'a mut Value {
    let is_variant = |v: &Value| match (v, step) {
        (Value::Object(fields), Step::Field(name)) => {
            fields.len() == 1
                && !fields.contains_key(name)
                && fields
                    .keys()
                    .all(|k| k.starts_with(|c: char| c.is_ascii_uppercase()))
        }
        _ => false,
    };
    if is_variant(here) {
        let Value::Object(fields) = here else {
            unreachable!()
        };
        fields.values_mut().next().expect("one variant")
    } else {
        here
    }
}

/// A variant with data written as RON text (`"Even(count: 60)"`), for the scene's enum
/// fields: a study can switch a layout, spread, shape or projection as a whole.
fn variant_value(field: &str, text: &str) -> Result<Value, String> {
    use super::{LedLayoutDef, LedSpreadDef, OperatorDef, ProjectionDef, ShapeDef};
    fn parse<T: serde::de::DeserializeOwned + serde::Serialize>(
        text: &str,
    ) -> Result<Value, String> {
        let value: T = ron::from_str(text).map_err(|e| {
            // The parser's message quotes the text it met.
            format!(
                "`{}`: {}",
                crate::input::excerpt(text),
                crate::input::excerpt(&e.to_string())
            )
        })?;
        Ok(serde_json::to_value(value).expect("plain data"))
    }
    match field {
        "layout" => parse::<LedLayoutDef>(text),
        "spread" => parse::<LedSpreadDef>(text),
        "shape" => parse::<ShapeDef>(text),
        "projection" => parse::<ProjectionDef>(text),
        "operator" => parse::<OperatorDef>(text),
        _ => Err(format!(
            "`{field}` is not a field a variant can be written for as text"
        )),
    }
}

/// `value` in the shape of `old`: a whole number where `old` is one, the same number for
/// every component where `old` is a list of numbers and `value` a number.
fn shaped_like(old: &Value, value: &Value) -> Result<Value, String> {
    match (old, value) {
        (Value::Number(o), Value::Number(v)) if (o.is_u64() || o.is_i64()) && v.is_f64() => {
            let f = v.as_f64().expect("a number");
            if f.fract() == 0.0 && f.abs() < 9.0e15 {
                Ok(if f >= 0.0 {
                    Value::from(f as u64)
                } else {
                    Value::from(f as i64)
                })
            } else {
                Err(format!(
                    "must be a whole number, got {}",
                    crate::input::shown(f)
                ))
            }
        }
        (Value::Array(items), Value::Number(_)) if items.iter().all(Value::is_number) => items
            .iter()
            .map(|item| shaped_like(item, value))
            .collect::<Result<Vec<_>, _>>()
            .map(Value::Array),
        (Value::Array(items), Value::Array(values)) if items.len() == values.len() => items
            .iter()
            .zip(values)
            .map(|(item, value)| shaped_like(item, value))
            .collect::<Result<Vec<_>, _>>()
            .map(Value::Array),
        _ => Ok(value.clone()),
    }
}

fn describe(value: &Value) -> &'static str {
    match value {
        Value::Null => "absent",
        Value::Bool(_) => "a flag",
        Value::Number(_) => "a number",
        Value::String(_) => "a name",
        Value::Array(_) => "a list",
        Value::Object(_) => "a group of fields",
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn paths_overlap_when_one_holds_the_other() {
        let path = |t: &str| t.parse::<FieldPath>().unwrap();
        assert!(path("material.r_min").overlaps(&path("material.r_min[0]")));
        assert!(path("material.r_min[0]").overlaps(&path("material.r_min")));
        assert!(path("material.r_min").overlaps(&path("material.r_min")));
        assert!(!path("material.r_min").overlaps(&path("material.r_max")));
        assert!(!path("material.r_min[0]").overlaps(&path("material.r_min[1]")));
        assert!(!path("leds[0].depth").overlaps(&path("leds[1].depth")));
        assert!(path("leds[0].layout").holds(&path("leds[0].layout.count")));
        assert!(!path("leds[0].layout.count").holds(&path("leds[0].layout")));
    }

    use super::*;
    use crate::scene::{LedLayoutDef, ShapeDef, default_scene};

    fn path(text: &str) -> FieldPath {
        text.parse().unwrap()
    }

    #[test]
    fn paths_reach_through_enum_variants_lists_and_vectors() {
        let scene = default_scene();
        assert_eq!(
            scene.field(&path("screens[0].shape.wall_width")).unwrap(),
            Value::from(0.07)
        );
        let changed = scene
            .with_fields([
                (&path("screens[0].shape.wall_width"), &Value::from(0.09)),
                (&path("material.r_min"), &Value::from(0.3)),
                (&path("projectors[0].position[2]"), &Value::from(0.6)),
                (&path("leds[1].layout.columns"), &Value::from(5.0)),
            ])
            .unwrap();
        assert!(matches!(
            changed.screens[0].shape,
            ShapeDef::Corner { wall_width, .. } if wall_width == 0.09
        ));
        assert_eq!(changed.material.r_min, [0.3; 3]);
        assert_eq!(changed.projectors[0].position, [0.0, 0.05, 0.6]);
        assert!(matches!(
            changed.leds[1].layout,
            LedLayoutDef::Honeycomb { columns: 5, .. }
        ));
        // Nothing else moved.
        let mut back = changed.clone();
        back.screens = scene.screens.clone();
        back.material = scene.material.clone();
        back.projectors = scene.projectors.clone();
        back.leds = scene.leds.clone();
        assert_eq!(back, scene);
    }

    #[test]
    fn a_variant_can_be_switched_as_ron_text() {
        let scene = default_scene();
        let changed = scene
            .with_fields([(&path("leds[0].layout"), &Value::from("Even(count: 30)"))])
            .unwrap();
        assert_eq!(changed.leds[0].layout, LedLayoutDef::Even { count: 30 });
        let error = scene
            .with_fields([(&path("leds[0].layout"), &Value::from("Evn(count: 30)"))])
            .unwrap_err();
        assert!(error.message.contains("Evn"), "{error}");
    }

    #[test]
    fn an_optional_field_the_scene_leaves_out_can_be_set() {
        let scene = default_scene();
        let changed = scene
            .with_fields([(&path("white_scale"), &Value::from(2.5))])
            .unwrap();
        assert_eq!(changed.white_scale, Some(2.5));
        let changed = scene
            .with_fields([(&path("projectors[0].lumens"), &Value::from(3000.0))])
            .unwrap();
        assert_eq!(changed.projectors[0].lumens, Some(3000.0));
        scene.settable(&path("projectors[0].lumens")).unwrap();
        scene.settable(&path("white_scale")).unwrap();
        let error = scene.settable(&path("leds[0].layout.pich")).unwrap_err();
        assert!(error.message.contains("no field `pich`"), "{error}");
    }

    #[test]
    fn setting_one_of_two_alternatives_replaces_the_other() {
        let scene = default_scene();
        assert!(scene.projectors[0].power.is_some() && scene.projectors[0].fov_y_deg.is_some());
        let changed = scene
            .with_fields([
                (&path("projectors[0].lumens"), &Value::from(2000.0)),
                (&path("projectors[0].throw_ratio"), &Value::from(1.5)),
            ])
            .unwrap();
        let projector = &changed.projectors[0];
        assert_eq!((projector.lumens, projector.power), (Some(2000.0), None));
        assert_eq!(
            (projector.throw_ratio, projector.fov_y_deg),
            (Some(1.5), None)
        );
        changed.build("lumens").unwrap();
        // Both of a pair at once is no choice.
        let error = scene
            .with_fields([
                (&path("projectors[0].power"), &Value::from(2.0)),
                (&path("projectors[0].lumens"), &Value::from(2000.0)),
            ])
            .unwrap_err();
        assert!(
            error.message.contains("is set with `projectors[0].power`"),
            "{error}"
        );
    }

    #[test]
    fn bad_paths_and_values_say_what_is_wrong() {
        let scene = default_scene();
        let error = scene.field(&path("leds[0].layout.pich")).unwrap_err();
        assert!(error.message.contains("no field `pich`"), "{error}");
        assert!(error.message.contains("pitch"), "{error}");
        let error = scene.field(&path("screens[3].name")).unwrap_err();
        assert!(error.message.contains("1 item"), "{error}");
        let error = scene
            .with_fields([(&path("leds[0].layout.rows"), &Value::from(2.5))])
            .unwrap_err();
        assert!(error.message.contains("whole number"), "{error}");
        let error = scene
            .with_fields([(&path("material.bogus"), &Value::from(1.0))])
            .unwrap_err();
        assert!(error.message.contains("unknown field `bogus`"), "{error}");
        assert_eq!(error.path, "material.bogus");
        for bad in ["", "a..b", "leds[x]", "leds[0", "le ds"] {
            assert!(bad.parse::<FieldPath>().is_err(), "{bad}");
        }
    }
}
