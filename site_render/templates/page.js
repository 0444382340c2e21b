// Progressive enhancement only: every panel reads without this script.
(function () {
  "use strict";
  // Predict-then-run: the run instructions open only after a choice is committed.
  document.querySelectorAll("fieldset.predict").forEach(function (box) {
    var id = box.dataset.exercise;
    var reveal = document.querySelector('details.reveal[data-exercise="' + id + '"]');
    var commit = box.querySelector("button.commit");
    var radios = box.querySelectorAll("input[type=radio]");
    radios.forEach(function (r) {
      r.addEventListener("change", function () { commit.disabled = false; });
    });
    commit.addEventListener("click", function () {
      var picked = box.querySelector("input[type=radio]:checked");
      if (!picked) { return; }
      radios.forEach(function (r) { r.disabled = true; });
      commit.disabled = true;
      commit.hidden = true;
      box.querySelector(".committed-choice").textContent = picked.value;
      box.querySelector(".committed").hidden = false;
      reveal.querySelectorAll(".choice-slot").forEach(function (s) {
        s.textContent = picked.value;
      });
      reveal.classList.add("unlocked");
      reveal.open = true;
    });
  });
})();
