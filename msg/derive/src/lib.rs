//! `#[derive(Message)]` and `#[derive(MsgEnum)]` for `onav-msg`: the struct is the one
//! description of a message (field order, names, ROS types from the Rust types, comments
//! from the doc comments); the generated code names `::onav_msg`.
//!
//! See the `onav-msg` crate docs for the attributes and an example.

use proc_macro::TokenStream;
use proc_macro2::{Span, TokenStream as TokenStream2};
use quote::{format_ident, quote};
use syn::{
    parse_macro_input, spanned::Spanned, Attribute, Data, DeriveInput, Error, Expr, ExprLit,
    Fields, Ident, Lit, LitStr, Meta, Path, Type,
};

/// Derives `onav_msg::Message` (with its `Field` and `Element` impls) for a struct with named
/// fields.
#[proc_macro_derive(Message, attributes(msg))]
pub fn derive_message(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    message(&input)
        .unwrap_or_else(Error::into_compile_error)
        .into()
}

/// Derives `onav_msg::MsgEnum`, `TryFrom<u32>` and an inherent `as_str` for a `#[repr(u32)]`
/// enum of unit variants.
#[proc_macro_derive(MsgEnum, attributes(msg))]
pub fn derive_msg_enum(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    msg_enum(&input)
        .unwrap_or_else(Error::into_compile_error)
        .into()
}

/// One constant line source of a struct.
enum ConstantSource {
    /// `constants = Enum`.
    Enum(Path),
    /// `constant = PATH`.
    Value(Path),
}

/// How a field is carried.
enum Kind {
    /// As its `Field` impl says.
    Plain,
    /// `#[msg(string)]`.
    Text,
    /// `#[msg(sequence(len = field))]`.
    Sequence(Ident),
}

/// One field of the struct.
struct FieldSpec {
    ident: Ident,
    ty: Type,
    docs: Vec<String>,
    kind: Kind,
    /// `#[msg(default_if_absent)]`: data that ends before the field reads as the struct's
    /// `Default` value of it.
    default_if_absent: bool,
}

fn message(input: &DeriveInput) -> syn::Result<TokenStream2> {
    let name = &input.ident;
    if !input.generics.params.is_empty() {
        return Err(Error::new(
            input.generics.span(),
            "#[derive(Message)] needs a struct without generic parameters",
        ));
    }
    let Data::Struct(data) = &input.data else {
        return Err(Error::new(
            name.span(),
            "#[derive(Message)] is for structs (use #[derive(MsgEnum)] for code enums)",
        ));
    };
    let Fields::Named(named) = &data.fields else {
        return Err(Error::new(
            name.span(),
            "#[derive(Message)] needs named fields",
        ));
    };

    // Struct attributes.
    let mut type_name: Option<LitStr> = None;
    let mut constants = Vec::new();
    for attr in msg_attrs(&input.attrs) {
        attr.parse_nested_meta(|meta| {
            if meta.path.is_ident("name") {
                type_name = Some(meta.value()?.parse()?);
            } else if meta.path.is_ident("constants") {
                constants.push(ConstantSource::Enum(meta.value()?.parse()?));
            } else if meta.path.is_ident("constant") {
                constants.push(ConstantSource::Value(meta.value()?.parse()?));
            } else {
                return Err(
                    meta.error("unknown #[msg] key on a message (name, constants, constant)")
                );
            }
            Ok(())
        })?;
    }
    let Some(type_name) = type_name else {
        return Err(Error::new(
            name.span(),
            "#[derive(Message)] needs #[msg(name = \"pkg/msg/Name\")]",
        ));
    };
    let type_value = type_name.value();
    let parts: Vec<&str> = type_value.split('/').collect();
    if parts.len() != 3 || parts[1] != "msg" || parts.iter().any(|p| p.is_empty()) {
        return Err(Error::new(
            type_name.span(),
            "a ROS 2 message type name is pkg/msg/Name",
        ));
    }

    // Fields.
    let mut fields: Vec<FieldSpec> = Vec::new();
    for field in &named.named {
        let ident = field
            .ident
            .clone()
            .ok_or_else(|| Error::new(field.span(), "a named field"))?;
        let mut kind = Kind::Plain;
        let mut default_if_absent = false;
        for attr in msg_attrs(&field.attrs) {
            attr.parse_nested_meta(|meta| {
                if meta.path.is_ident("string") {
                    kind = Kind::Text;
                } else if meta.path.is_ident("default_if_absent") {
                    default_if_absent = true;
                } else if meta.path.is_ident("sequence") {
                    let mut len = None;
                    meta.parse_nested_meta(|inner| {
                        if inner.path.is_ident("len") {
                            len = Some(inner.value()?.parse::<Ident>()?);
                            Ok(())
                        } else {
                            Err(inner.error("sequence takes len = count_field"))
                        }
                    })?;
                    let len = len.ok_or_else(|| meta.error("sequence needs len = count_field"))?;
                    kind = Kind::Sequence(len);
                } else {
                    return Err(meta.error(
                        "unknown #[msg] key on a field (string, sequence, default_if_absent)",
                    ));
                }
                Ok(())
            })?;
        }
        if let Kind::Sequence(len) = &kind {
            if !fields.iter().any(|f| f.ident == *len) {
                return Err(Error::new(
                    len.span(),
                    "the count field of a sequence must come before it",
                ));
            }
        }
        if default_if_absent && matches!(kind, Kind::Sequence(_)) {
            return Err(Error::new(
                ident.span(),
                "default_if_absent is for plain and string fields, not sequences",
            ));
        }
        if !default_if_absent && fields.iter().any(|f| f.default_if_absent) {
            return Err(Error::new(
                ident.span(),
                "the fields after a #[msg(default_if_absent)] field must be default_if_absent too (fields added later go at the end)",
            ));
        }
        fields.push(FieldSpec {
            ident,
            ty: field.ty.clone(),
            docs: docs(&field.attrs),
            kind,
            default_if_absent,
        });
    }

    // The definition's lines.
    let mut lines = Vec::new();
    let header = comment(&docs(&input.attrs));
    if !header.is_empty() {
        lines.push(text_line(&format!("{header}\n")));
    }
    if !constants.is_empty() {
        for source in &constants {
            lines.push(match source {
                ConstantSource::Enum(path) => quote! {
                    ::onav_msg::schema::Line::Constants {
                        constants: <#path as ::onav_msg::MsgEnum>::CONSTANTS,
                    }
                },
                ConstantSource::Value(path) => {
                    let last = path
                        .segments
                        .last()
                        .map(|s| s.ident.to_string())
                        .unwrap_or_default();
                    quote! {
                        ::onav_msg::schema::Line::Constants {
                            constants: &[::onav_msg::schema::Constant::of(#last, &#path, #path as i128)],
                        }
                    }
                }
            });
        }
        lines.push(text_line("\n"));
    }

    let mut mins = Vec::new();
    let mut maxs = Vec::new();
    let mut hints = Vec::new();
    let mut writes = Vec::new();
    let mut block_writes = Vec::new();
    let mut reads = Vec::new();
    let mut inits = Vec::new();
    for f in &fields {
        let FieldSpec {
            ident,
            ty,
            docs,
            kind,
            default_if_absent,
        } = f;
        let field_name = ident.to_string();
        let local = format_ident!("field_{}", ident);
        let doc = comment(docs);
        if !doc.is_empty() {
            lines.push(text_line(&doc));
        }
        let codec = match kind {
            Kind::Plain => quote! { <::onav_msg::field::Plain as ::onav_msg::field::Codec<#ty>> },
            Kind::Text => quote! { <::onav_msg::field::Text as ::onav_msg::field::Codec<#ty>> },
            Kind::Sequence(_) => {
                quote! { <::onav_msg::field::Sequence as ::onav_msg::field::CountedCodec<#ty>> }
            }
        };
        lines.push(quote! {
            ::onav_msg::schema::Line::Field { ty: #codec::TYPE, name: #field_name }
        });
        // A field that may be absent adds nothing to the least size of the message.
        if *default_if_absent {
            mins.push(quote! { 0 });
        } else {
            mins.push(quote! { #codec::MIN_CDR });
        }
        maxs.push(quote! { #codec::MAX_CDR });
        match kind {
            Kind::Plain | Kind::Text => {
                hints.push(quote! { #codec::size_hint(&self.#ident) });
                writes.push(quote! { #codec::write(&self.#ident, w) });
                block_writes.push(quote! { #codec::write_block(&self.#ident, b) });
                if *default_if_absent {
                    // Data written before the field existed ends here.
                    reads.push(quote! {
                        let #local = if r.remaining() == 0 {
                            <#name as ::core::default::Default>::default().#ident
                        } else {
                            #codec::read(r, schema)?
                        };
                    });
                } else {
                    reads.push(quote! { let #local = #codec::read(r, schema)?; });
                }
            }
            Kind::Sequence(len) => {
                let count = quote! { ::onav_msg::field::Count::count(self.#len) };
                let len_local = format_ident!("field_{}", len);
                let len_name = len.to_string();
                hints.push(quote! { #codec::size_hint(&self.#ident, #count) });
                writes.push(quote! { #codec::write(&self.#ident, #count, w) });
                block_writes.push(quote! { #codec::write_block(&self.#ident, #count, b) });
                reads.push(quote! {
                    let #local = #codec::read(
                        r,
                        schema,
                        ::onav_msg::field::Count::count(#len_local),
                        #field_name,
                        #len_name,
                    )?;
                });
            }
        }
        inits.push(quote! { #ident: #local });
    }

    Ok(quote! {
        impl ::onav_msg::Field for #name {
            const TYPE: ::onav_msg::schema::FieldType = ::onav_msg::schema::FieldType {
                element: ::onav_msg::schema::ElementType::Message {
                    definition: &<#name as ::onav_msg::Message>::DEFINITION,
                },
                array: ::onav_msg::schema::Array::Single,
            };
            const MIN_CDR: usize = 0 #(+ #mins)*;
            const MAX_CDR: usize = 0 #(+ #maxs)*;

            #[inline]
            fn size_hint(&self) -> usize {
                0 #(+ #hints)*
            }

            #[inline]
            fn write(&self, w: &mut ::onav_msg::cdr::CdrWriter<'_>) {
                if <Self as ::onav_msg::Field>::MAX_CDR <= ::onav_msg::cdr::BLOCK_LEN {
                    // Bounded and small: one append, plain stores.
                    w.block(|b| ::onav_msg::Field::write_block(self, b));
                } else {
                    ::onav_msg::Message::write_fields(self, w);
                }
            }

            #[inline]
            #[allow(unused_variables)]
            fn write_block(&self, b: &mut ::onav_msg::cdr::Block<'_>) {
                #(#block_writes;)*
            }

            #[allow(unused_variables)]
            fn read(
                r: &mut ::onav_msg::cdr::CdrReader<'_>,
                schema: &'static str,
            ) -> ::core::result::Result<Self, ::onav_msg::DecodeError> {
                #(#reads)*
                ::core::result::Result::Ok(#name { #(#inits),* })
            }
        }

        impl ::onav_msg::Element for #name {}

        impl ::onav_msg::Message for #name {
            const DEFINITION: ::onav_msg::schema::Definition = ::onav_msg::schema::Definition {
                name: #type_name,
                lines: &[#(#lines),*],
            };
            const SCHEMA_TEXT: &'static str = ::onav_msg::schema_text!(#name);

            #[inline]
            #[allow(unused_variables)]
            fn write_fields(&self, w: &mut ::onav_msg::cdr::CdrWriter<'_>) {
                #(#writes;)*
            }
        }
    })
}

fn msg_enum(input: &DeriveInput) -> syn::Result<TokenStream2> {
    let name = &input.ident;
    let Data::Enum(data) = &input.data else {
        return Err(Error::new(name.span(), "#[derive(MsgEnum)] is for enums"));
    };
    let mut repr_u32 = false;
    for attr in input.attrs.iter().filter(|a| a.path().is_ident("repr")) {
        attr.parse_nested_meta(|meta| {
            if meta.path.is_ident("u32") {
                repr_u32 = true;
            }
            Ok(())
        })?;
    }
    if !repr_u32 {
        return Err(Error::new(
            name.span(),
            "#[derive(MsgEnum)] needs #[repr(u32)]: payloads store the code as a u32",
        ));
    }
    let mut prefix = String::new();
    for attr in msg_attrs(&input.attrs) {
        attr.parse_nested_meta(|meta| {
            if meta.path.is_ident("prefix") {
                prefix = meta.value()?.parse::<LitStr>()?.value();
                Ok(())
            } else {
                Err(meta.error("unknown #[msg] key on an enum (prefix)"))
            }
        })?;
    }
    let mut constants = Vec::new();
    let mut names = Vec::new();
    let mut codes = Vec::new();
    let mut arms = Vec::new();
    for (i, variant) in data.variants.iter().enumerate() {
        if !matches!(variant.fields, Fields::Unit) {
            return Err(Error::new(
                variant.span(),
                "#[derive(MsgEnum)] needs unit variants",
            ));
        }
        let v = &variant.ident;
        let snake = snake_case(&v.to_string());
        let constant = format!("{prefix}{}", snake.to_uppercase());
        let code = format_ident!("CODE_{}", i);
        constants.push(quote! {
            ::onav_msg::schema::Constant {
                ty: <u32 as ::onav_msg::Scalar>::ROS_TYPE,
                name: #constant,
                value: #name::#v as i128,
            }
        });
        names.push(quote! { #name::#v => #snake });
        codes.push(quote! { const #code: u32 = #name::#v as u32; });
        arms.push(quote! { #code => ::core::result::Result::Ok(#name::#v) });
    }
    Ok(quote! {
        impl ::onav_msg::MsgEnum for #name {
            const CONSTANTS: &'static [::onav_msg::schema::Constant] = &[#(#constants),*];
            #[inline]
            fn code(self) -> u32 {
                self as u32
            }
        }

        impl #name {
            /// The snake_case name used in logs and reports.
            pub fn as_str(self) -> &'static str {
                match self {
                    #(#names),*
                }
            }
        }

        impl ::core::convert::TryFrom<u32> for #name {
            type Error = ::onav_msg::UnknownCode;
            fn try_from(code: u32) -> ::core::result::Result<Self, ::onav_msg::UnknownCode> {
                #(#codes)*
                match code {
                    #(#arms,)*
                    other => ::core::result::Result::Err(::onav_msg::UnknownCode(other)),
                }
            }
        }
    })
}

/// The `#[msg(...)]` attributes.
fn msg_attrs(attrs: &[Attribute]) -> impl Iterator<Item = &Attribute> {
    attrs.iter().filter(|a| a.path().is_ident("msg"))
}

/// The doc comment lines (`///` or `#[doc = "..."]` with a literal), one leading space cut.
fn docs(attrs: &[Attribute]) -> Vec<String> {
    attrs
        .iter()
        .filter(|a| a.path().is_ident("doc"))
        .filter_map(|a| match &a.meta {
            Meta::NameValue(nv) => match &nv.value {
                Expr::Lit(ExprLit {
                    lit: Lit::Str(s), ..
                }) => Some(s.value()),
                _ => None,
            },
            _ => None,
        })
        .flat_map(|text| {
            // `split`, not `lines`: an empty `///` is an empty line, not none.
            text.split('\n')
                .map(|l| l.strip_prefix(' ').unwrap_or(l).trim_end().to_owned())
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Doc lines as `ros2msg` comment lines: `# text\n` each, markdown links and code marks
/// dropped, leading and trailing blank lines left out.
fn comment(docs: &[String]) -> String {
    let first = docs.iter().position(|l| !l.is_empty());
    let last = docs.iter().rposition(|l| !l.is_empty());
    let (Some(first), Some(last)) = (first, last) else {
        return String::new();
    };
    let mut out = String::new();
    for line in &docs[first..=last] {
        let plain = plain_text(line);
        if plain.is_empty() {
            out.push_str("#\n");
        } else {
            out.push_str("# ");
            out.push_str(&plain);
            out.push('\n');
        }
    }
    out
}

/// Markdown to plain text: `[`x`]` and `[x](url)` links become `x`, backticks go.
fn plain_text(line: &str) -> String {
    let chars: Vec<char> = line.chars().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '[' {
            if let Some(close) = chars[i + 1..].iter().position(|&c| c == ']') {
                let inner: String = chars[i + 1..i + 1 + close].iter().collect();
                let after = i + 1 + close + 1;
                let is_code_link =
                    inner.starts_with('`') && inner.ends_with('`') && inner.len() > 1;
                let is_url_link = chars.get(after) == Some(&'(');
                if is_code_link || is_url_link {
                    out.push_str(&inner);
                    i = after;
                    if is_url_link {
                        // Skip the (target).
                        if let Some(end) = chars[after..].iter().position(|&c| c == ')') {
                            i = after + end + 1;
                        }
                    }
                    continue;
                }
            }
        }
        out.push(c);
        i += 1;
    }
    out.replace('`', "")
}

/// A literal text line of the definition.
fn text_line(text: &str) -> TokenStream2 {
    let lit = LitStr::new(text, Span::call_site());
    quote! { ::onav_msg::schema::Line::Text { text: #lit } }
}

/// `GoalReached` to `goal_reached` (`HTTPServer` to `http_server`).
fn snake_case(name: &str) -> String {
    let chars: Vec<char> = name.chars().collect();
    let mut out = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if c.is_uppercase() && i > 0 {
            let prev = chars[i - 1];
            let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
            if prev.is_lowercase() || prev.is_ascii_digit() || (prev.is_uppercase() && next_lower) {
                out.push('_');
            }
        }
        out.extend(c.to_lowercase());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_become_snake_case() {
        assert_eq!(snake_case("Run"), "run");
        assert_eq!(snake_case("GoalReached"), "goal_reached");
        assert_eq!(snake_case("HTTPServer"), "http_server");
        assert_eq!(snake_case("Mode2Fast"), "mode2_fast");
    }

    #[test]
    fn doc_markdown_becomes_plain_comments() {
        assert_eq!(
            plain_text("[`Body::TRACKED`] and/or [`Body::OCCLUDED`]."),
            "Body::TRACKED and/or Body::OCCLUDED."
        );
        assert_eq!(
            plain_text("Orientation as a unit quaternion, `[w, x, y, z]`."),
            "Orientation as a unit quaternion, [w, x, y, z]."
        );
        assert_eq!(
            plain_text("see [the paper](https://x.invalid/p)"),
            "see the paper"
        );
        assert_eq!(
            comment(&[
                "".into(),
                "One.".into(),
                "".into(),
                "Two.".into(),
                "".into()
            ]),
            "# One.\n#\n# Two.\n"
        );
    }
}
