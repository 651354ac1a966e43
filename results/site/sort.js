// Click a column header of a table.sortable to sort its rows (again: reverse). Cells sort by their
// data-v attribute (a number; "" = no value, always last), else by their text. A header's column is its
// data-col attribute (two header rows: group headers span several columns and do not sort), else its index.
document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.tHead.querySelectorAll("th");
  Array.prototype.forEach.call(heads, function (th) {
    if (th.colSpan > 1) { return; }
    var col = th.hasAttribute("data-col") ? parseInt(th.getAttribute("data-col"), 10) : th.cellIndex;
    th.addEventListener("click", function () {
      var asc = th.getAttribute("aria-sort") !== "ascending";
      Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("aria-sort"); });
      th.setAttribute("aria-sort", asc ? "ascending" : "descending");
      var key = function (row) {
        var c = row.cells[col], v = c.getAttribute("data-v");
        return v === null ? c.textContent.trim().toLowerCase() : (v === "" ? null : parseFloat(v));
      };
      var body = table.tBodies[0];
      Array.prototype.slice.call(body.rows).sort(function (a, b) {
        var x = key(a), y = key(b);
        if (x === null || y === null) { return x === y ? 0 : (x === null ? 1 : -1); }
        var r = (typeof x === "number" && typeof y === "number") ? x - y : String(x).localeCompare(String(y));
        return asc ? r : -r;
      }).forEach(function (row) { body.appendChild(row); });
    });
  });
});
