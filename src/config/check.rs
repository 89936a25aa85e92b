//! Small validation helpers shared by the sections: each returns an
//! [`Invalid`] naming the key path, so section code reads as a list of rules.

use super::error::Invalid;

/// Result of a validation rule.
pub type Check = Result<(), Invalid>;

/// `value > 0` (finite is checked globally before sections run).
pub fn positive(path: &str, value: f64, unit: &str) -> Check {
    if value > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            path,
            format!("must be > 0 {unit}, got {value}"),
        ))
    }
}

/// `value >= 0`.
pub fn non_negative(path: &str, value: f64, unit: &str) -> Check {
    if value >= 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(
            path,
            format!("must be >= 0 {unit}, got {value}"),
        ))
    }
}

/// `lo <= value <= hi` for any ordered, printable value.
pub fn in_range<T: PartialOrd + std::fmt::Display>(path: &str, value: T, lo: T, hi: T) -> Check {
    if lo <= value && value <= hi {
        Ok(())
    } else {
        Err(Invalid::new(
            path,
            format!("must be in [{lo}, {hi}], got {value}"),
        ))
    }
}

/// Fail with `reason` unless `ok`.
pub fn ensure(ok: bool, path: &str, reason: impl FnOnce() -> String) -> Check {
    if ok {
        Ok(())
    } else {
        Err(Invalid::new(path, reason()))
    }
}

/// Every float in `doc` (a serialised config) is finite. Done once over the
/// whole document so no field, present or future, can smuggle in a NaN or
/// an infinity (TOML has literals for both).
pub fn all_finite(doc: &toml::Value) -> Check {
    fn walk(v: &toml::Value, path: &mut String) -> Check {
        match v {
            toml::Value::Float(x) if !x.is_finite() => Err(Invalid::new(
                path.clone(),
                format!("must be a finite number, got {x}"),
            )),
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let len = path.len();
                    if !path.is_empty() {
                        path.push('.');
                    }
                    path.push_str(k);
                    walk(v, path)?;
                    path.truncate(len);
                }
                Ok(())
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    let len = path.len();
                    path.push_str(&format!("[{i}]"));
                    walk(v, path)?;
                    path.truncate(len);
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
    walk(doc, &mut String::new())
}

/// A `[T; N]` that must be given as exactly N values. serde's array impl
/// reads N elements and the TOML deserializer silently drops any extra
/// ones, so `q0 = [1, 2, 3, 4, 5]` would parse as four joints: every
/// fixed-size array in the schema goes through this instead.
#[derive(Debug)]
pub struct Exact<T, const N: usize>(pub [T; N]);

impl<'de, T: serde::Deserialize<'de>, const N: usize> serde::Deserialize<'de> for Exact<T, N> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T, const N: usize>(std::marker::PhantomData<T>);
        impl<'de, T: serde::Deserialize<'de>, const N: usize> serde::de::Visitor<'de> for V<T, N> {
            type Value = Exact<T, N>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "an array of exactly {N} values")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Self::Value, A::Error> {
                let v = collect(&mut seq)?;
                let len = v.len();
                v.try_into()
                    .map(Exact)
                    .map_err(|_| serde::de::Error::custom(length_message(N, len, "values")))
            }
        }
        d.deserialize_seq(V::<T, N>(std::marker::PhantomData))
    }
}

fn collect<'de, T: serde::Deserialize<'de>, A: serde::de::SeqAccess<'de>>(
    seq: &mut A,
) -> Result<Vec<T>, A::Error> {
    let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(64));
    while let Some(x) = seq.next_element()? {
        v.push(x);
    }
    Ok(v)
}

fn length_message(n: usize, len: usize, what: &str) -> String {
    format!(
        "expected exactly {n} {what}, got {len}{}",
        if len > n {
            format!(" (entry [{n}] and later are extra)")
        } else {
            String::new()
        }
    )
}

/// Deserialise `[T; N]` strictly (see [`Exact`]), saying what the entries
/// are in the length error.
pub fn exactly<'de, D, T, const N: usize>(d: D, what: &str) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    use serde::Deserialize as _;
    use serde::de::Error as _;
    let v: Vec<T> = Vec::deserialize(d)?;
    let len = v.len();
    v.try_into()
        .map_err(|_| D::Error::custom(length_message(N, len, what)))
}

/// Serde `deserialize_with`: a strict `[T; N]` of plain values.
pub fn arr<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    exactly(d, "values")
}

/// Serde `deserialize_with`: a strict `[[T; M]; N]`.
pub fn arr2<'de, D, T, const M: usize, const N: usize>(d: D) -> Result<[[T; M]; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let rows: [Exact<T, M>; N] = exactly(d, "rows")?;
    Ok(rows.map(|r| r.0))
}

/// Serde `deserialize_with`: one entry per joint.
pub fn per_joint<'de, D, T>(d: D) -> Result<[T; crate::servo::N_JOINTS], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    exactly(d, "entries (one per joint, the arm has 4)")
}

/// Serde `deserialize_with`: one `[a, b]` pair per joint.
pub fn per_joint_pairs<'de, D, T>(d: D) -> Result<[[T; 2]; crate::servo::N_JOINTS], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    let rows: [Exact<T, 2>; crate::servo::N_JOINTS] =
        exactly(d, "entries (one per joint, the arm has 4)")?;
    Ok(rows.map(|r| r.0))
}
