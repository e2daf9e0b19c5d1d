// Typesets the TeX that pymdownx.arithmatex (generic mode) writes into the pages:
// <span class="arithmatex">\(...\)</span> inline and <div class="arithmatex">\[...\]</div>
// for display equations. Only those elements are rendered, so a dollar sign or a
// backslash elsewhere in a page is left alone. `document$` is Material's page observable:
// it emits on the first load and after every instant-navigation page change.
document$.subscribe(({ body }) => {
  for (const element of body.querySelectorAll(".arithmatex")) {
    renderMathInElement(element, {
      delimiters: [
        { left: "\\(", right: "\\)", display: false },
        { left: "\\[", right: "\\]", display: true },
      ],
      throwOnError: false,
    });
  }
});
