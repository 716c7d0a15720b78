-- tb_mc_fix_sim: the simulation forms of mc_fix_smul, mc_fix_sadd and
-- mc_fix_ssub (fpga_vhdl/mc_fix_pkg.vhd, translate_off) against numeric_std's
-- "*", "+" and "-", which synthesis sees instead.  Self-checking, no cocotb:
-- cocotb_tests/test_mc_fix.py runs it and reads the closing report.
--
-- For every pair of operand widths 1..max_w_g: the corner values (0, 1, -1,
-- the minimum and maximum of each width, and their neighbours) crossed, then
-- random pairs; beside them operands with a metavalue ('X', 'U', 'Z', '-':
-- all 'X' out, as numeric_std) and with 'H'/'L' (read as '1'/'0'), and widths
-- past the integer form's limit (numeric_std itself).  mutate_g adds 1 to
-- every expected sum so that a test can see the bench fail.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use ieee.math_real.all;

use work.mc_fix_pkg.all;

entity tb_mc_fix_sim is
  generic (
    max_w_g  : positive := 36;    -- operand widths 1..max_w_g
    random_g : natural  := 24;    -- random pairs per pair of widths
    mutate_g : boolean  := false  -- expect a + b + 1: the bench must report mismatches
  );
end entity tb_mc_fix_sim;

architecture sim of tb_mc_fix_sim is
begin
  p_main : process
    variable checked, errors : natural := 0;
    variable seed1, seed2    : positive := 17;

    procedure check(a, b : signed) is
      variable e : signed(maximum(a'length, b'length) - 1 downto 0);
    begin
      e := a + b;
      if mutate_g then
        e := e + 1;
      end if;
      if mc_fix_smul(a, b) /= a * b or mc_fix_sadd(a, b) /= e or mc_fix_ssub(a, b) /= a - b then
        if errors < 10 then
          report "tb_mc_fix_sim: MISMATCH a=" & to_string(a) & " b=" & to_string(b) severity error;
        end if;
        errors := errors + 1;
      end if;
      checked := checked + 1;
    end procedure;

    impure function random_word(w : positive) return signed is
      variable r : signed(w - 1 downto 0);
      variable u : real;
    begin
      for k in 0 to w - 1 loop
        uniform(seed1, seed2, u);
        if u < 0.5 then
          r(k) := '0';
        else
          r(k) := '1';
        end if;
      end loop;
      return r;
    end function;

    -- corner k (0..6) of width w: 0, 1, -1, min, max, min + 1, max - 1
    function corner(w : positive; k : natural) return signed is
      variable r : signed(w - 1 downto 0) := (others => '0');
    begin
      case k is
        when 0 => null;
        when 1 => r(0) := '1';
        when 2 => r := (others => '1');
        when 3 => r(w - 1) := '1';
        when 4 => r := (others => '1'); r(w - 1) := '0';
        when 5 => r(w - 1) := '1'; r(0) := '1';
        when others => r := (others => '1'); r(w - 1) := '0'; r(0) := '0';
      end case;
      return r;
    end function;

    variable a4, b4 : signed(3 downto 0);
    variable x3     : signed(2 downto 0);
  begin
    for wa in 1 to max_w_g loop
      for wb in 1 to max_w_g loop
        for i in 0 to 6 loop
          for j in 0 to 6 loop
            check(corner(wa, i), corner(wb, j));
          end loop;
        end loop;
        for n in 1 to random_g loop
          check(random_word(wa), random_word(wb));
        end loop;
      end loop;
    end loop;
    -- past the integer form's limit (a'length + b'length > 98): numeric_std itself
    for n in 1 to 20 loop
      check(random_word(60), random_word(60));
    end loop;
    -- metavalues: 'X' everywhere out, as numeric_std (whose "=" would say false: compared
    -- as images); 'H' and 'L' as '1' and '0'
    for m in 0 to 3 loop
      x3 := "010";
      case m is
        when 0 => x3(1) := 'X';
        when 1 => x3(1) := 'U';
        when 2 => x3(1) := 'Z';
        when others => x3(1) := '-';
      end case;
      if to_string(mc_fix_smul(x3, "0101")) /= to_string(x3 * signed'("0101"))
         or to_string(mc_fix_sadd(x3, "0101")) /= to_string(x3 + signed'("0101"))
         or to_string(mc_fix_ssub("0101", x3)) /= to_string(signed'("0101") - x3) then
        report "tb_mc_fix_sim: MISMATCH with a metavalue " & to_string(x3) severity error;
        errors := errors + 1;
      end if;
      checked := checked + 1;
    end loop;
    a4 := "H0L1";
    b4 := "1H0L";
    if to_string(mc_fix_smul(a4, b4)) /= to_string(a4 * b4)
       or to_string(mc_fix_sadd(a4, b4)) /= to_string(a4 + b4)
       or to_string(mc_fix_ssub(a4, b4)) /= to_string(a4 - b4) then
      report "tb_mc_fix_sim: MISMATCH with H/L" severity error;
      errors := errors + 1;
    end if;
    checked := checked + 1;
    report "tb_mc_fix_sim: " & integer'image(checked) & " checked, " & integer'image(errors) & " mismatches";
    wait;
  end process p_main;
end architecture sim;
